//! Links `ctcr` as a position-dependent executable on Linux with glibc.
//!
//! A position-independent `ctcr` has about 13,000 relative relocations in
//! its read-only data (vtables, string tables); the dynamic loader applies
//! them at every start and copies some 60 pages on write to do so, about
//! 0.12 ms of a `ctcr calibrate` that takes 3 ms. The code is still
//! compiled position-independent, so the linker resolves those addresses
//! once, at link time. Shared libraries, stack and heap stay randomised;
//! only the executable's own address is fixed. `CTCR_PIE=1 cargo build`
//! links a position-independent one.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=CTCR_PIE");
    let is = |key: &str, value: &str| std::env::var(key).is_ok_and(|v| v == value);
    if is("CARGO_CFG_TARGET_OS", "linux")
        && is("CARGO_CFG_TARGET_ENV", "gnu")
        && std::env::var_os("CTCR_PIE").is_none()
    {
        println!("cargo:rustc-link-arg-bins=-no-pie");
    }
}
