//! The fuzz seeds committed in `core/fuzz/seeds/` are exactly what this file generates, and
//! they stay what they were made to be (valid files, or a valid file's header), so that a
//! format change cannot silently turn the corpus into noise.
//!
//! Seeds are weight files of seeded random weights, never trained weights. Regenerate with
//! `EDDY_WRITE_FUZZ_SEEDS=1 cargo test -p eddy-core --test fuzz_seeds`.

use std::path::PathBuf;

use eddy_core::weights::{NetworkWeights, decode_into};
use eddy_core::{DqnWeights, IqnWeights};

#[allow(dead_code)]
mod common;
use common::{dqn, encoded, iqn};

fn seeds() -> Vec<(&'static str, Vec<u8>)> {
    let iqn = encoded(iqn());
    let dqn = encoded(dqn());
    let iqn_header = iqn[..iqn.len() - 4 * IqnWeights::PARAMS].to_vec();
    let dqn_header = dqn[..dqn.len() - 4 * DqnWeights::PARAMS].to_vec();
    vec![
        ("iqn_seed11.eddy", iqn),
        ("dqn_seed12.eddy", dqn),
        ("iqn_header.bin", iqn_header),
        ("dqn_header.bin", dqn_header),
    ]
}

#[test]
fn committed_fuzz_seeds_are_current() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds/decode_weights");
    let write = std::env::var_os("EDDY_WRITE_FUZZ_SEEDS").is_some();
    for (name, bytes) in seeds() {
        let path = dir.join(name);
        if write {
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(&path, &bytes).unwrap();
        }
        let committed = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(committed == bytes, "{name} is stale: regenerate (module docs)");
    }
    let mut iqn = Box::new(IqnWeights::zeroed());
    let mut dqn = Box::new(DqnWeights::zeroed());
    assert_eq!(decode_into(&std::fs::read(dir.join("iqn_seed11.eddy")).unwrap(), iqn.as_mut()), Ok(()));
    assert_eq!(decode_into(&std::fs::read(dir.join("dqn_seed12.eddy")).unwrap(), dqn.as_mut()), Ok(()));
}
