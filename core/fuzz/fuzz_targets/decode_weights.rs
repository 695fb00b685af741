//! Arbitrary bytes into eddy-core's weight decoder, for both networks.
//!
//! Checked on every input, beyond "no panic": a refused file leaves the destination as it
//! was; an accepted one holds exactly the payload's values (re-encoding gives the same
//! payload bytes) and `inspect` agrees with the decoder about the architecture.
#![no_main]

use eddy_core::weights::{NetworkWeights, decode_into, encode_into, inspect};
use eddy_core::{DqnWeights, IqnWeights};
use libfuzzer_sys::fuzz_target;

fn check<W: NetworkWeights + PartialEq>(data: &[u8], zeroed: fn() -> W) {
    let mut out = Box::new(zeroed());
    match decode_into(data, out.as_mut()) {
        Err(_) => assert!(*out == zeroed(), "a refused file changed the destination"),
        Ok(()) => {
            let info = inspect(data).expect("inspect refuses a file decode_into accepts");
            assert_eq!(info.architecture, Some(W::ARCH));
            let mut again = vec![0u8; W::ENCODED_LEN_MAX];
            let n = encode_into(out.as_ref(), &mut again).expect("ENCODED_LEN_MAX suffices");
            let payload = 4 * W::PARAMS;
            assert_eq!(&again[n - payload..n], &data[data.len() - payload..], "decoded values differ from the payload");
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let _ = inspect(data);
    check(data, IqnWeights::zeroed);
    check(data, DqnWeights::zeroed);
});
