//! The help texts: each subcommand is described by the same sentence in
//! `ctcr --help`'s list and on its own `--help`, and its own flags are
//! there (the subcommands' flags are declared to clap only when one is
//! parsed; see `Lazy` in `main.rs`).

mod common;

use common::ctcr_ok;

/// `(name, description)` of every subcommand `ctcr --help` lists.
fn listed_subcommands() -> Vec<(String, String)> {
    let top = ctcr_ok(&["--help"]);
    let list = top
        .split("Commands:\n")
        .nth(1)
        .expect("`ctcr --help` lists its commands");
    list.lines()
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| {
            let (name, description) = l.trim().split_once(' ')?;
            Some((name.to_string(), description.trim().to_string()))
        })
        .filter(|(name, _)| name != "help")
        .collect()
}

#[test]
fn every_subcommand_help_opens_with_its_listed_description() {
    let subcommands = listed_subcommands();
    assert!(subcommands.len() >= 15, "{subcommands:?}");
    for (name, description) in subcommands {
        for flag in ["--help", "-h"] {
            let help = ctcr_ok(&[&name, flag]);
            assert_eq!(
                help.lines().next(),
                Some(description.as_str()),
                "`ctcr {name} {flag}`"
            );
            assert!(help.contains("Options:"), "`ctcr {name} {flag}`:\n{help}");
        }
    }
}

#[test]
fn a_subcommand_help_lists_its_own_flags() {
    let help = ctcr_ok(&["calibrate", "--help"]);
    for flag in [
        "--sensor <SENSOR>",
        "--signal <",
        "--joint <",
        "--json <",
        "--quiet",
    ] {
        assert!(help.contains(flag), "{flag} missing from:\n{help}");
    }
    let help = ctcr_ok(&["run", "--help"]);
    assert!(help.contains("--robot <"), "{help}");
    assert!(!help.contains("--signal <"), "{help}");
}
