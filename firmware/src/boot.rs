//! The boot check of the embedded weights.
//!
//! Each `.eddy` blob is in flash twice: as the file's bytes (`include_bytes!`) and as the
//! `static` that build.rs decoded from the same bytes on the host. At boot eddy-core's own
//! decoder runs over the bytes (magic, version, architecture, shapes, length, CRC-32,
//! finiteness) with a destination that writes nothing and instead compares every value with
//! the `static`. So the planner runs from a flash-resident layout that this very image has
//! proven equal to a valid file, without 143 KB of RAM and without `unsafe`.

use eddy_core::crc32::crc32;
use eddy_core::weights::{LayerParams, NetworkWeights, TensorSpec, decode_into, inspect};
use eddy_core::{Architecture, DqnWeights, IqnWeights};
use eddy_link::{WeightsFault, WeightsState, WeightsStatus};

use crate::weights;

/// The IQN file as embedded (empty if the image was built without `EDDY_FW_IQN`).
pub static IQN_BLOB: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/iqn.eddy"));
/// The DQN file as embedded (empty if the image was built without `EDDY_FW_DQN`).
pub static DQN_BLOB: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/dqn.eddy"));

/// Most layers of any network (the DQN has 9).
const MAX_LAYERS: usize = 9;

/// One layer's comparison: every value the decoder would write must equal the reference's.
#[derive(Clone, Copy)]
struct Compare {
    reference: Option<&'static dyn LayerParams>,
    differs: bool,
}

impl LayerParams for Compare {
    fn shape(&self) -> (usize, usize) {
        self.reference.map_or((0, 0), |r| r.shape())
    }

    fn load(&mut self, weight: &mut dyn Iterator<Item = f32>, bias: &mut dyn Iterator<Item = f32>) {
        let Some(reference) = self.reference else {
            self.differs = true;
            return;
        };
        // `for_each` visits weights `[out, in]` row-major, then biases: the order of `load`.
        let mut incoming = weight.chain(bias);
        let mut differs = false;
        reference.for_each(&mut |r| differs |= incoming.next().map(f32::to_bits) != Some(r.to_bits()));
        differs |= incoming.next().is_some();
        self.differs |= differs;
    }

    fn for_each(&self, f: &mut dyn FnMut(f32)) {
        if let Some(r) = self.reference {
            r.for_each(f);
        }
    }
}

/// A decoding destination that compares instead of writing (see the module docs).
struct Verify<W: 'static> {
    layers: [Compare; MAX_LAYERS],
    _network: core::marker::PhantomData<&'static W>,
}

impl<W: NetworkWeights> Verify<W> {
    fn new(reference: &'static W) -> Self {
        Verify {
            layers: core::array::from_fn(|i| Compare { reference: reference.layer(i), differs: false }),
            _network: core::marker::PhantomData,
        }
    }

    fn differs(&self) -> bool {
        self.layers.iter().any(|l| l.differs)
    }
}

impl<W: NetworkWeights> NetworkWeights for Verify<W> {
    const ARCH: Architecture = W::ARCH;
    const TENSORS: &'static [TensorSpec] = W::TENSORS;

    fn layer(&self, index: usize) -> Option<&dyn LayerParams> {
        self.layers.get(index).filter(|l| l.reference.is_some()).map(|l| l as &dyn LayerParams)
    }

    fn layer_mut(&mut self, index: usize) -> Option<&mut dyn LayerParams> {
        self.layers.get_mut(index).filter(|l| l.reference.is_some()).map(|l| l as &mut dyn LayerParams)
    }
}

fn check<W: NetworkWeights>(blob: &[u8], decoded: &'static W) -> WeightsStatus {
    let len = blob.len() as u32;
    let crc32 = crc32(blob);
    let architecture = inspect(blob).map_or(0, |info| info.architecture.map_or(0xFF, Architecture::id));
    if blob.is_empty() {
        return WeightsStatus { len, crc32, architecture, state: WeightsState::Absent };
    }
    let mut verify = Verify::new(decoded);
    let state = match decode_into(blob, &mut verify) {
        Err(e) => WeightsState::Invalid(WeightsFault::Decode(e)),
        Ok(()) if verify.differs() => WeightsState::Invalid(WeightsFault::LayoutMismatch),
        Ok(()) => WeightsState::Valid,
    };
    WeightsStatus { len, crc32, architecture, state }
}

/// Checks the IQN blob.
pub fn check_iqn() -> WeightsStatus {
    check::<IqnWeights>(IQN_BLOB, &weights::IQN)
}

/// Checks the DQN blob.
pub fn check_dqn() -> WeightsStatus {
    check::<DqnWeights>(DQN_BLOB, &weights::DQN)
}
