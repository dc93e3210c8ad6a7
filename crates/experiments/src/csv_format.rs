//! Fixed-decimal numbers in CSV records: the experiments' CSV files have
//! always written a fixed number of decimals (not serde's shortest
//! round-trip form), and scripts read them that way.

use serde::Serializer;

/// Serializes an `f64` with six decimals (`{:.6}`).
pub fn six_decimals<S: Serializer>(value: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(&format_args!("{value:.6}"))
}

/// Serializes an `f64` with nine decimals (`{:.9}`).
pub fn nine_decimals<S: Serializer>(value: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(&format_args!("{value:.9}"))
}

/// Writes `records` as CSV with a header row from their field names.
pub fn write_records<T: serde::Serialize>(
    records: impl IntoIterator<Item = T>,
    out: impl std::io::Write,
) -> Result<(), csv::Error> {
    let mut w = csv::Writer::from_writer(out);
    for r in records {
        w.serialize(r)?;
    }
    w.flush()?;
    Ok(())
}
