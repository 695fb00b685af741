//! Links with `nopanic.ld` (an entry point and output sections, nothing else) and drops every
//! section not reachable from the entry, so that only live code can reference the undefined
//! symbol of the panic handler.

fn main() {
    let dir = std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR");
    println!("cargo:rustc-link-search={dir}");
    println!("cargo:rustc-link-arg-bins=-Tnopanic.ld");
    println!("cargo:rustc-link-arg-bins=--gc-sections");
    println!("cargo:rerun-if-changed=nopanic.ld");
    println!("cargo:rerun-if-changed=build.rs");
}
