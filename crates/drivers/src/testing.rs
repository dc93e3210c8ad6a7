//! What the drivers' tests and the emulators' tests both expect of the
//! drivers (feature `testing`, which only their dev-dependencies turn on).

/// The commands [`crate::aurora::Aurora::open`] sends, in order, to a
/// tracker whose two tools come up as handles 0A and 0B, after `PHSR:01`
/// lists the handles to free and it frees those (`freed`, e.g. `PHF:0C`).
pub fn aurora_startup(freed: &[&'static str]) -> Vec<&'static str> {
    let mut want = vec!["INIT:", "COMM:50000", "VER:4", "APIREV:", "PHSR:01"];
    want.extend(freed);
    want.extend([
        "PHSR:02",
        "PINIT:0A",
        "PHSR:02",
        "PINIT:0B",
        "PHSR:02",
        "PHSR:03",
        "PENA:0AD",
        "PENA:0BD",
        "PHSR:04",
        "PHINF:0A0001",
        "PHINF:0B0001",
    ]);
    want
}
