//! Links `ctcr` as a position-dependent executable on Linux with glibc.
//!
//! A position-independent `ctcr` has about 13,000 relative relocations in
//! its read-only data (vtables, string tables); the dynamic loader applies
//! them at every start and copies some 60 pages on write to do so, about
//! 0.12 ms of a `ctcr calibrate` that takes 3 ms. Linked position-dependent,
//! the executable's addresses are fixed when it is linked, so there is
//! nothing to relocate. The cost: the executable's own code and data sit
//! at a fixed address (shared libraries, stack, heap and mappings stay
//! randomised), which makes a memory-safety bug easier to exploit. Setting
//! `CTCR_PIE` (to any value) when building links a position-independent
//! `ctcr`, as does a static build (`+crt-static`, which rustc links as a
//! static PIE).

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=CTCR_PIE");
    let is = |key: &str, value: &str| std::env::var(key).is_ok_and(|v| v == value);
    let static_crt = std::env::var("CARGO_CFG_TARGET_FEATURE")
        .is_ok_and(|features| features.split(',').any(|f| f == "crt-static"));
    if is("CARGO_CFG_TARGET_OS", "linux")
        && is("CARGO_CFG_TARGET_ENV", "gnu")
        && !static_crt
        && std::env::var_os("CTCR_PIE").is_none()
    {
        println!("cargo:rustc-link-arg-bins=-no-pie");
    }
}
