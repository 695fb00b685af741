//! The committed header `include/eddy.h` is what cbindgen generates from `src/lib.rs` now.
//! `EDDY_BLESS=1 cargo test -p eddy-capi --test header` rewrites it.

use std::path::Path;

#[test]
fn the_committed_header_is_current() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).expect("capi/cbindgen.toml");
    let mut generated = Vec::new();
    cbindgen::Builder::new()
        .with_config(config)
        .with_src(dir.join("src/lib.rs"))
        .generate()
        .expect("cbindgen parses src/lib.rs")
        .write(&mut generated);
    let generated = String::from_utf8(generated).expect("UTF-8 header");
    let path = dir.join("include/eddy.h");
    if std::env::var_os("EDDY_BLESS").is_some() {
        std::fs::write(&path, &generated).expect("write include/eddy.h");
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "capi/include/eddy.h is stale: run `EDDY_BLESS=1 cargo test -p eddy-capi --test header` and commit it"
    );
    // The header names every function the library exports.
    for name in ["eddy_iqn_init", "eddy_iqn_load", "eddy_iqn_configure", "eddy_iqn_decide", "eddy_iqn_last_quantiles"] {
        assert!(generated.contains(&format!("{name}(")), "{name} is missing from the header");
    }
}
