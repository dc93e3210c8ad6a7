//! Reading and writing `joint.csv` and `signal.csv` (the recording
//! contracts in `docs/architecture.md`).

use std::io::Write;
use std::path::Path;

use ctcr_sensors::SensorKind;

use crate::error::ColumnRole;
use crate::{CalibError, TimeSeries};

/// Streams one recording file: the header `time_s,<columns>`, then one row
/// per sample, every number in its shortest exact decimal form (nothing of
/// the raw data is rounded away).
///
/// ```
/// let mut w = ctcr_calib::io::StreamWriter::new(Vec::new(), &["alpha_deg"]).unwrap();
/// w.row(1.5, &[-0.25]).unwrap();
/// assert_eq!(String::from_utf8(w.into_inner().unwrap()).unwrap(), "time_s,alpha_deg\n1.5,-0.25\n");
/// ```
pub struct StreamWriter<W: Write> {
    csv: csv::Writer<W>,
    width: usize,
}

impl<W: Write> StreamWriter<W> {
    /// Writes the header to `out`.
    pub fn new(out: W, columns: &[&str]) -> std::io::Result<Self> {
        let mut csv = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(out);
        csv.write_field("time_s").map_err(into_io)?;
        for c in columns {
            csv.write_field(c).map_err(into_io)?;
        }
        csv.write_record(None::<&[u8]>).map_err(into_io)?;
        Ok(Self {
            csv,
            width: columns.len(),
        })
    }

    /// Appends one sample; `values` must have one entry per column.
    pub fn row(&mut self, time_s: f64, values: &[f64]) -> std::io::Result<()> {
        if values.len() != self.width {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!(
                    "a row of {} values for {} columns",
                    values.len(),
                    self.width
                ),
            ));
        }
        let mut buf = ryu::Buffer::new();
        self.csv.write_field(buf.format(time_s)).map_err(into_io)?;
        for v in values {
            self.csv.write_field(buf.format(*v)).map_err(into_io)?;
        }
        self.csv.write_record(None::<&[u8]>).map_err(into_io)
    }

    /// Pushes everything written so far to the underlying writer.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.csv.flush()
    }

    /// Flushes and returns the underlying writer.
    pub fn into_inner(self) -> std::io::Result<W> {
        self.csv.into_inner().map_err(|e| e.into_error())
    }
}

fn into_io(e: csv::Error) -> std::io::Error {
    match e.into_kind() {
        csv::ErrorKind::Io(e) => e,
        other => std::io::Error::other(format!("{other:?}")),
    }
}

/// `joint.csv` text (`time_s,alpha_deg`) of `(time_s, alpha_deg)` rows.
pub fn joint_csv(rows: &[(f64, f64)]) -> String {
    let mut w = StreamWriter::new(Vec::with_capacity(rows.len() * 32 + 20), &["alpha_deg"])
        .expect("writing to memory cannot fail");
    for &(t, a) in rows {
        w.row(t, &[a]).expect("writing to memory cannot fail");
    }
    String::from_utf8(w.into_inner().expect("writing to memory cannot fail"))
        .expect("CSV of numbers is UTF-8")
}

/// `signal.csv` text: `time_s` and the sensor's `columns`; a row without
/// one value per column is an `InvalidInput` error.
pub fn signal_csv(columns: &[&str], rows: &[(f64, Vec<f64>)]) -> std::io::Result<String> {
    let mut w = StreamWriter::new(Vec::with_capacity(rows.len() * 48 + 40), columns)?;
    for (t, v) in rows {
        w.row(*t, v)?;
    }
    String::from_utf8(w.into_inner()?).map_err(std::io::Error::other)
}

/// A recording read from disk, with the repairs that were made.
#[derive(Debug, Clone, Default)]
pub struct Loaded {
    /// The series (joint: degrees; signal: the sensor's unit).
    pub series: TimeSeries,
    /// Human-readable notes on repaired rows.
    pub warnings: Vec<String>,
    /// The raw columns the series was computed from, in the series' order,
    /// when it is not a column itself (Hall: bx, by, bz before the
    /// magnitude). One axis at its limit saturates the sensor although the
    /// magnitude is not constant; the calibration looks at each of them.
    pub columns: Vec<Vec<f64>>,
}

/// Unit of a time column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TimeUnit {
    /// Seconds (the contract's `time_s`).
    #[default]
    S,
    /// Milliseconds.
    Ms,
    /// Microseconds.
    Us,
    /// Nanoseconds.
    Ns,
}

impl TimeUnit {
    /// Seconds per unit.
    pub fn seconds(self) -> f64 {
        match self {
            TimeUnit::S => 1.0,
            TimeUnit::Ms => 1e-3,
            TimeUnit::Us => 1e-6,
            TimeUnit::Ns => 1e-9,
        }
    }
}

impl std::str::FromStr for TimeUnit {
    type Err = CalibError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "s" => Ok(TimeUnit::S),
            "ms" => Ok(TimeUnit::Ms),
            "us" | "µs" => Ok(TimeUnit::Us),
            "ns" => Ok(TimeUnit::Ns),
            other => Err(CalibError::Setting(format!(
                "unknown time unit '{other}': use s, ms, us or ns"
            ))),
        }
    }
}

/// How a recording file that is not in ctcr's own layout is to be read.
/// The default reads the contract: a header row, `time_s` in seconds and
/// the sensor kind's column names.
#[derive(Debug, Clone, Default)]
pub struct Layout {
    /// Column names of a file without a header row, in order. `None`: the
    /// first row is the header. A file given names whose first row holds no
    /// number at all has its header row replaced by them (with a warning).
    pub names: Option<Vec<String>>,
    /// Name of the time column; `None`: `time_s`.
    pub time_column: Option<String>,
    /// Unit of the time column.
    pub time_unit: TimeUnit,
    /// Names of the value columns; `None`: the contract's. Joint: one, the
    /// angle in degrees. Signal: inductive one; Hall three (bx, by, bz; the
    /// magnitude is used) or one (the magnitude); EM three (x, y, z; y is
    /// used) or one (y).
    pub value_columns: Option<Vec<String>>,
}

impl Layout {
    fn time(&self) -> &str {
        self.time_column.as_deref().unwrap_or("time_s")
    }

    fn values(&self, what: &str, allowed: &[usize]) -> Result<Option<&[String]>, CalibError> {
        match &self.value_columns {
            Some(v) if !allowed.contains(&v.len()) => Err(CalibError::Setting(format!(
                "{what} takes {} value column(s), {} were given ({})",
                allowed
                    .iter()
                    .map(|n| n.to_string())
                    .collect::<Vec<_>>()
                    .join(" or "),
                v.len(),
                v.join(",")
            ))),
            Some(v) => Ok(Some(v.as_slice())),
            None => Ok(None),
        }
    }
}

/// Reads `joint.csv`: columns `time_s,alpha_deg`.
pub fn read_joint(path: &Path) -> Result<Loaded, CalibError> {
    read_joint_as(path, &Layout::default())
}

/// Reads `signal.csv` for a sensor kind; the kind chooses the columns.
pub fn read_signal(path: &Path, kind: SensorKind) -> Result<Loaded, CalibError> {
    read_signal_as(path, kind, [0.0; 3], &Layout::default())
}

/// [`read_joint`] on bytes already in memory (`path` names them in errors).
pub fn read_joint_bytes(path: &Path, bytes: &[u8]) -> Result<Loaded, CalibError> {
    read_joint_bytes_as(path, bytes, &Layout::default())
}

/// [`read_joint`] of a file in another layout.
pub fn read_joint_as(path: &Path, layout: &Layout) -> Result<Loaded, CalibError> {
    let bytes = read_bytes(path)?;
    read_joint_bytes_as(path, &bytes, layout)
}

/// [`read_joint_as`] on bytes already in memory.
pub fn read_joint_bytes_as(
    path: &Path,
    bytes: &[u8],
    layout: &Layout,
) -> Result<Loaded, CalibError> {
    let table = Table::parse(path, bytes, layout.names.as_deref())?;
    let alpha = layout
        .values("the joint stream", &[1])?
        .map_or("alpha_deg", |v| v[0].as_str());
    let hint = format!("the joint stream needs `{},{alpha}`", layout.time());
    let t = table.column(&[layout.time()], &hint, ColumnRole::Time)?;
    let a = table.column(&[alpha], &hint, ColumnRole::Alpha)?;
    table.series("joint", layout.time_unit, &[], |row| Ok((row[t], row[a])))
}

/// [`read_signal`] on bytes already in memory.
pub fn read_signal_bytes(
    path: &Path,
    bytes: &[u8],
    kind: SensorKind,
) -> Result<Loaded, CalibError> {
    read_signal_bytes_as(path, bytes, kind, [0.0; 3], &Layout::default())
}

/// [`read_signal`] subtracting a background field (mT) measured without the
/// target from Hall vector columns before taking the magnitude.
pub fn read_signal_with(
    path: &Path,
    kind: SensorKind,
    hall_background_mt: [f64; 3],
) -> Result<Loaded, CalibError> {
    read_signal_as(path, kind, hall_background_mt, &Layout::default())
}

/// [`read_signal_with`] on bytes already in memory.
pub fn read_signal_bytes_with(
    path: &Path,
    bytes: &[u8],
    kind: SensorKind,
    hall_background_mt: [f64; 3],
) -> Result<Loaded, CalibError> {
    read_signal_bytes_as(path, bytes, kind, hall_background_mt, &Layout::default())
}

/// [`read_signal_with`] of a file in another layout.
pub fn read_signal_as(
    path: &Path,
    kind: SensorKind,
    hall_background_mt: [f64; 3],
    layout: &Layout,
) -> Result<Loaded, CalibError> {
    let bytes = read_bytes(path)?;
    read_signal_bytes_as(path, &bytes, kind, hall_background_mt, layout)
}

/// [`read_signal_as`] on bytes already in memory.
pub fn read_signal_bytes_as(
    path: &Path,
    bytes: &[u8],
    kind: SensorKind,
    hall_background_mt: [f64; 3],
    layout: &Layout,
) -> Result<Loaded, CalibError> {
    let table = Table::parse(path, bytes, layout.names.as_deref())?;
    let time = layout.time();
    let t = table.column(
        &[time],
        &format!("every signal file needs a `{time}` column"),
        ColumnRole::Time,
    )?;
    let unit = layout.time_unit;
    match kind {
        SensorKind::Inductive => {
            let name = layout
                .values("an inductive signal", &[1])?
                .map_or("value", |v| v[0].as_str());
            let v = table.column(
                &[name],
                &format!("an inductive signal is `{time},{name}`"),
                ColumnRole::Values,
            )?;
            table.series("signal", unit, &[], |row| Ok((row[t], row[v])))
        }
        SensorKind::Hall => {
            let names = layout.values("a Hall signal", &[1, 3])?;
            let magnitude = match names {
                Some([b]) => Some(b.as_str()),
                Some(_) => None,
                None => table.find("b_mT").map(|_| "b_mT"),
            };
            if let Some(b) = magnitude {
                let b = table.column(
                    &[b],
                    &format!("a Hall signal is `{time},{b}`"),
                    ColumnRole::Values,
                )?;
                return table.series("signal", unit, &[], |row| Ok((row[t], row[b])));
            }
            let axes: Vec<&str> = match names {
                Some(v) => v.iter().map(String::as_str).collect(),
                None => vec!["bx_mT", "by_mT", "bz_mT"],
            };
            let hint = format!(
                "a Hall signal is `{time},{}` or `{time},b_mT`",
                axes.join(",")
            );
            let bx = table.column(&[axes[0]], &hint, ColumnRole::Values)?;
            let by = table.column(&[axes[1]], &hint, ColumnRole::Values)?;
            let bz = table.column(&[axes[2]], &hint, ColumnRole::Values)?;
            let [gx, gy, gz] = hall_background_mt;
            table.series("signal", unit, &[bx, by, bz], |row| {
                let b = ((row[bx] - gx).powi(2) + (row[by] - gy).powi(2) + (row[bz] - gz).powi(2))
                    .sqrt();
                Ok((row[t], b))
            })
        }
        SensorKind::Em => {
            let y_name = match layout.values("an EM signal", &[1, 3])? {
                Some([y]) => y.as_str(),
                Some(v) => v[1].as_str(),
                None => "y_mm",
            };
            let y = table.column(
                &[y_name],
                &format!("an EM signal is `{time},x_mm,{y_name},z_mm` (y is used)"),
                ColumnRole::Values,
            )?;
            table.series("signal", unit, &[], |row| Ok((row[t], row[y])))
        }
    }
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, CalibError> {
    std::fs::read(path).map_err(|source| CalibError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Field separator of a CSV text, from its first line that is neither blank
/// nor a comment: tab (a tab is never part of a number), else comma.
/// Semicolons are refused: files that use them usually write decimal commas,
/// which would be misread.
pub fn delimiter(path: &Path, text: &str) -> Result<u8, CalibError> {
    let first = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .unwrap_or("");
    if first.contains('\t') {
        Ok(b'\t')
    } else if first.contains(',') || !first.contains(';') {
        Ok(b',')
    } else {
        Err(CalibError::Semicolon {
            path: path.to_path_buf(),
        })
    }
}

/// Why a field is not a number, with a hint for decimal commas.
fn not_a_number(f: &str) -> String {
    if f.contains(',') && f.replace(',', ".").parse::<f64>().is_ok() {
        format!("'{f}' is not a number (decimal commas are not read; export with decimal points)")
    } else {
        format!("'{f}' is not a number")
    }
}

/// A numeric CSV table: header names and rows of parsed numbers.
struct Table<'a> {
    path: &'a Path,
    header: Vec<String>,
    /// Where the column names come from, for messages.
    names_given: bool,
    /// Line number of each data row.
    lines: Vec<u64>,
    /// The rows' values, `header.len()` per row (one buffer: a recording
    /// has thousands of rows, and a vector each would cost more than
    /// parsing them).
    values: Vec<f64>,
    warnings: Vec<String>,
}

/// A field as text, trimmed of surrounding whitespace (the file was
/// checked to be UTF-8 as a whole, and fields split at ASCII bytes).
fn field(bytes: &[u8]) -> &str {
    std::str::from_utf8(bytes.trim_ascii()).unwrap_or("")
}

fn fields(rec: &csv::ByteRecord) -> impl Iterator<Item = &str> {
    rec.iter().map(field)
}

impl<'a> Table<'a> {
    fn row(&self, k: usize) -> &[f64] {
        let width = self.header.len();
        &self.values[k * width..(k + 1) * width]
    }

    fn parse(path: &'a Path, bytes: &[u8], names: Option<&[String]>) -> Result<Self, CalibError> {
        if bytes.iter().all(|b| b.is_ascii_whitespace()) {
            return Err(CalibError::Empty {
                path: path.to_path_buf(),
            });
        }
        if bytes.contains(&0) {
            return Err(CalibError::NotText {
                path: path.to_path_buf(),
                detail: "it contains NUL bytes".into(),
            });
        }
        let text = std::str::from_utf8(bytes).map_err(|e| CalibError::NotText {
            path: path.to_path_buf(),
            detail: format!("invalid UTF-8 at byte {}", e.valid_up_to()),
        })?;
        let delim = delimiter(path, text)?;
        let ends_with_newline = text.ends_with('\n');
        let mut reader = csv::ReaderBuilder::new()
            .comment(Some(b'#'))
            .delimiter(delim)
            .has_headers(false)
            .flexible(true)
            .from_reader(text.as_bytes());
        let not_text = |e: csv::Error| CalibError::NotText {
            path: path.to_path_buf(),
            detail: e.to_string(),
        };
        let mut rec = csv::ByteRecord::new();
        let mut warnings = Vec::new();
        // The first record: a header, or (with names given) data or a
        // header to replace.
        let mut pending = None;
        if reader.read_byte_record(&mut rec).map_err(not_text)? {
            pending = Some(rec.clone());
        }
        let first_is_header = pending
            .as_ref()
            .is_some_and(|r| fields(r).all(|f| f.parse::<f64>().is_err()));
        let header: Vec<String> = match names {
            Some(names) => {
                if first_is_header {
                    if let Some(r) = pending.take() {
                        warnings.push(format!(
                            "{}: replaced its header row ({}) by the given column names ({})",
                            path.display(),
                            fields(&r).collect::<Vec<_>>().join(","),
                            names.join(",")
                        ));
                    }
                }
                names.to_vec()
            }
            None => {
                let Some(r) = pending.take() else {
                    return Err(CalibError::Empty {
                        path: path.to_path_buf(),
                    });
                };
                let header: Vec<String> = fields(&r).map(str::to_string).collect();
                // A first row that is all numbers is data: the header is missing.
                if header.iter().all(|f| f.parse::<f64>().is_ok()) {
                    return Err(CalibError::NoHeader {
                        path: path.to_path_buf(),
                        first: header.join(","),
                    });
                }
                header
            }
        };
        let width = header.len();
        let whose = if names.is_some() {
            "column names were given"
        } else {
            "the header has"
        };
        let mut lines = Vec::with_capacity(text.len() / 16);
        let mut values = Vec::with_capacity(text.len() / 8);
        // A row that does not parse is an error unless it is the last one
        // of a file without a final newline (a recorder killed mid-write):
        // decided once the next record is known.
        let mut bad: Option<(u64, String)> = None;
        loop {
            let r = match pending.take() {
                Some(r) => r,
                None => {
                    if !reader.read_byte_record(&mut rec).map_err(not_text)? {
                        break;
                    }
                    std::mem::take(&mut rec)
                }
            };
            if let Some((line, detail)) = bad.take() {
                return Err(CalibError::BadRow {
                    path: path.to_path_buf(),
                    line,
                    detail,
                });
            }
            let line = r.position().map(|p| p.line()).unwrap_or(0);
            let start = values.len();
            let parsed: Result<(), String> = if r.len() < width {
                Err(if names.is_some() {
                    format!("{} fields, {width} {whose}", r.len())
                } else {
                    format!("{} fields, {whose} {width}", r.len())
                })
            } else {
                fields(&r).take(width).try_for_each(|f| {
                    values.push(f.parse::<f64>().map_err(|_| not_a_number(f))?);
                    Ok(())
                })
            };
            match parsed {
                Ok(()) => lines.push(line),
                Err(detail) => {
                    values.truncate(start);
                    bad = Some((line, detail));
                }
            }
            rec = r;
        }
        if let Some((line, detail)) = bad {
            if ends_with_newline {
                return Err(CalibError::BadRow {
                    path: path.to_path_buf(),
                    line,
                    detail,
                });
            }
            warnings.push(format!(
                "{}: dropped the truncated last line {line} ({detail})",
                path.display()
            ));
        }
        Ok(Self {
            path,
            header,
            names_given: names.is_some(),
            lines,
            values,
            warnings,
        })
    }

    fn find(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    fn column(&self, names: &[&str], hint: &str, role: ColumnRole) -> Result<usize, CalibError> {
        names
            .iter()
            .find_map(|n| self.find(n))
            .ok_or_else(|| CalibError::MissingColumn {
                path: self.path.to_path_buf(),
                column: names[0].to_string(),
                found: if self.names_given {
                    format!("{} (as named)", self.header.join(","))
                } else {
                    self.header.join(",")
                },
                hint: hint.to_string(),
                role,
            })
    }

    /// Extracts (time, value) per row, rejecting non-finite numbers; times
    /// are converted from `unit` to seconds. The `raw` columns (indices) go
    /// along into [`Loaded::columns`], in the repaired series' order.
    fn series(
        self,
        name: &str,
        unit: TimeUnit,
        raw: &[usize],
        pick: impl Fn(&[f64]) -> Result<(f64, f64), CalibError>,
    ) -> Result<Loaded, CalibError> {
        let scale = unit.seconds();
        let mut out = Vec::with_capacity(self.lines.len());
        for (k, line) in self.lines.iter().enumerate() {
            let (t, v) = pick(self.row(k))?;
            let t = t * scale;
            if !t.is_finite() || !v.is_finite() {
                return Err(CalibError::BadRow {
                    path: self.path.to_path_buf(),
                    line: *line,
                    detail: "NaN or infinite value; remove or re-record the sample".into(),
                });
            }
            out.push((t, v));
        }
        if out.is_empty() {
            return Err(CalibError::Empty {
                path: self.path.to_path_buf(),
            });
        }
        let (series, kept, mut w) =
            TimeSeries::repaired_indexed(&format!("{} ({name})", self.path.display()), out);
        let columns = raw
            .iter()
            .map(|&c| kept.iter().map(|&k| self.row(k)[c]).collect())
            .collect();
        let mut warnings = self.warnings;
        warnings.append(&mut w);
        Ok(Loaded {
            series,
            warnings,
            columns,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("test.csv")
    }

    #[test]
    fn reads_comments_extra_columns_and_hall_magnitude() {
        let csv = b"# bench 1\ntime_s,bx_mT,by_mT,bz_mT,temp\n0.0,3,4,0,25\n0.1,0,0,2,25\n";
        let l = read_signal_bytes(p(), csv, SensorKind::Hall).unwrap();
        assert_eq!(l.series.value, vec![5.0, 2.0]);
        assert!(l.warnings.is_empty());
    }

    #[test]
    fn truncated_last_line_is_dropped_with_a_warning() {
        let csv = b"time_s,alpha_deg\n0,1\n1,2\n2,";
        let l = read_joint_bytes(p(), csv).unwrap();
        assert_eq!(l.series.len(), 2);
        assert_eq!(l.warnings.len(), 1);
    }

    #[test]
    fn bad_inputs_are_named() {
        let e = read_joint_bytes(p(), b"time_s;alpha_deg\n0;1\n").unwrap_err();
        assert!(matches!(e, CalibError::Semicolon { .. }), "{e}");
        let e = read_joint_bytes(p(), b"time_s,angle\n0,1\n").unwrap_err();
        assert!(e.to_string().contains("alpha_deg"), "{e}");
        let e = read_joint_bytes(p(), b"time_s,alpha_deg\n0,NaN\n1,2\n").unwrap_err();
        assert!(e.to_string().contains("line 2"), "{e}");
        let e = read_joint_bytes(p(), b"").unwrap_err();
        assert!(matches!(e, CalibError::Empty { .. }));
        let e = read_joint_bytes(p(), &[0xff, 0xfe, 0x00, 0x12, 0x80]).unwrap_err();
        assert!(matches!(e, CalibError::NotText { .. }));
        let e = read_joint_bytes(p(), b"time_s,alpha_deg\n0,1\nx,2\n3,4\n").unwrap_err();
        assert!(e.to_string().contains("line 3"), "{e}");
        let e = read_joint_bytes(p(), b"time_s,alpha_deg\n").unwrap_err();
        assert!(matches!(e, CalibError::Empty { .. }));
    }
}
