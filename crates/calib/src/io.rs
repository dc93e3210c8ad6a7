//! Reading and writing `joint.csv` and `signal.csv` (the recording
//! contracts in `docs/architecture.md`).

use std::io::Write;
use std::path::Path;

use ctcr_sensors::SensorKind;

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
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The series (joint: degrees; signal: the sensor's unit).
    pub series: TimeSeries,
    /// Human-readable notes on repaired rows.
    pub warnings: Vec<String>,
}

/// Reads `joint.csv`: columns `time_s,alpha_deg`.
pub fn read_joint(path: &Path) -> Result<Loaded, CalibError> {
    let bytes = read_bytes(path)?;
    read_joint_bytes(path, &bytes)
}

/// Reads `signal.csv` for a sensor kind; the kind chooses the columns.
pub fn read_signal(path: &Path, kind: SensorKind) -> Result<Loaded, CalibError> {
    let bytes = read_bytes(path)?;
    read_signal_bytes(path, &bytes, kind)
}

/// [`read_joint`] on bytes already in memory (`path` names them in errors).
pub fn read_joint_bytes(path: &Path, bytes: &[u8]) -> Result<Loaded, CalibError> {
    let table = Table::parse(path, bytes)?;
    let t = table.column(&["time_s"], "the joint stream needs `time_s,alpha_deg`")?;
    let a = table.column(&["alpha_deg"], "the joint stream needs `time_s,alpha_deg`")?;
    table.series("joint", |row| Ok((row[t], row[a])))
}

/// [`read_signal`] on bytes already in memory.
pub fn read_signal_bytes(
    path: &Path,
    bytes: &[u8],
    kind: SensorKind,
) -> Result<Loaded, CalibError> {
    read_signal_bytes_with(path, bytes, kind, [0.0; 3])
}

/// [`read_signal`] subtracting a background field (mT) measured without the
/// target from Hall vector columns before taking the magnitude.
pub fn read_signal_with(
    path: &Path,
    kind: SensorKind,
    hall_background_mt: [f64; 3],
) -> Result<Loaded, CalibError> {
    let bytes = read_bytes(path)?;
    read_signal_bytes_with(path, &bytes, kind, hall_background_mt)
}

/// [`read_signal_with`] on bytes already in memory.
pub fn read_signal_bytes_with(
    path: &Path,
    bytes: &[u8],
    kind: SensorKind,
    hall_background_mt: [f64; 3],
) -> Result<Loaded, CalibError> {
    let table = Table::parse(path, bytes)?;
    let t = table.column(&["time_s"], "every signal file needs a `time_s` column")?;
    match kind {
        SensorKind::Inductive => {
            let v = table.column(&["value"], "an inductive signal is `time_s,value`")?;
            table.series("signal", |row| Ok((row[t], row[v])))
        }
        SensorKind::Hall => {
            if let Some(b) = table.find("b_mT") {
                return table.series("signal", |row| Ok((row[t], row[b])));
            }
            let hint = "a Hall signal is `time_s,bx_mT,by_mT,bz_mT` or `time_s,b_mT`";
            let bx = table.column(&["bx_mT"], hint)?;
            let by = table.column(&["by_mT"], hint)?;
            let bz = table.column(&["bz_mT"], hint)?;
            let [gx, gy, gz] = hall_background_mt;
            table.series("signal", |row| {
                let b = ((row[bx] - gx).powi(2) + (row[by] - gy).powi(2) + (row[bz] - gz).powi(2))
                    .sqrt();
                Ok((row[t], b))
            })
        }
        SensorKind::Em => {
            let y = table.column(
                &["y_mm"],
                "an EM signal is `time_s,x_mm,y_mm,z_mm` (y is used)",
            )?;
            table.series("signal", |row| Ok((row[t], row[y])))
        }
    }
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, CalibError> {
    std::fs::read(path).map_err(|source| CalibError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A numeric CSV table: header names and rows of parsed numbers.
struct Table<'a> {
    path: &'a Path,
    header: Vec<String>,
    /// (line number, values) per data row.
    rows: Vec<(u64, Vec<f64>)>,
    warnings: Vec<String>,
}

impl<'a> Table<'a> {
    fn parse(path: &'a Path, bytes: &[u8]) -> Result<Self, CalibError> {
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
        let ends_with_newline = text.ends_with('\n');
        let mut reader = csv::ReaderBuilder::new()
            .comment(Some(b'#'))
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let header: Vec<String> = reader
            .headers()
            .map_err(|e| CalibError::NotText {
                path: path.to_path_buf(),
                detail: e.to_string(),
            })?
            .iter()
            .map(|s| s.to_string())
            .collect();
        if header.len() == 1 && header[0].contains(';') {
            return Err(CalibError::Semicolon {
                path: path.to_path_buf(),
            });
        }
        let width = header.len();
        let mut records = Vec::new();
        for rec in reader.records() {
            let rec = rec.map_err(|e| CalibError::NotText {
                path: path.to_path_buf(),
                detail: e.to_string(),
            })?;
            let line = rec.position().map(|p| p.line()).unwrap_or(0);
            records.push((line, rec));
        }
        let mut rows = Vec::with_capacity(records.len());
        let mut warnings = Vec::new();
        let last = records.len().saturating_sub(1);
        for (i, (line, rec)) in records.iter().enumerate() {
            let parsed: Result<Vec<f64>, String> = if rec.len() < width {
                Err(format!("{} fields, the header has {width}", rec.len()))
            } else {
                rec.iter()
                    .take(width)
                    .map(|f| {
                        f.parse::<f64>()
                            .map_err(|_| format!("'{f}' is not a number"))
                    })
                    .collect()
            };
            match parsed {
                Ok(v) => rows.push((*line, v)),
                // A recorder killed mid-write leaves a partial last line: drop it.
                Err(detail) if i == last && !ends_with_newline => warnings.push(format!(
                    "{}: dropped the truncated last line {line} ({detail})",
                    path.display()
                )),
                Err(detail) => {
                    return Err(CalibError::BadRow {
                        path: path.to_path_buf(),
                        line: *line,
                        detail,
                    })
                }
            }
        }
        Ok(Self {
            path,
            header,
            rows,
            warnings,
        })
    }

    fn find(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    fn column(&self, names: &[&str], hint: &str) -> Result<usize, CalibError> {
        names
            .iter()
            .find_map(|n| self.find(n))
            .ok_or_else(|| CalibError::MissingColumn {
                path: self.path.to_path_buf(),
                column: names[0].to_string(),
                found: self.header.join(","),
                hint: hint.to_string(),
            })
    }

    /// Extracts (time, value) per row, rejecting non-finite numbers.
    fn series(
        self,
        name: &str,
        pick: impl Fn(&[f64]) -> Result<(f64, f64), CalibError>,
    ) -> Result<Loaded, CalibError> {
        let mut out = Vec::with_capacity(self.rows.len());
        for (line, row) in &self.rows {
            let (t, v) = pick(row)?;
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
        let (series, mut w) =
            TimeSeries::repaired(&format!("{} ({name})", self.path.display()), out);
        let mut warnings = self.warnings;
        warnings.append(&mut w);
        Ok(Loaded { series, warnings })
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
