//! Reading and writing `joint.csv` and `signal.csv` (the recording
//! contracts in `docs/architecture.md`).

use std::io::Write;
use std::path::Path;

use ctcr_sensors::SensorKind;

use crate::error::ColumnRole;
use crate::{CalibError, TimeSeries};

mod decimal;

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
    joint_of(Table::read(path, layout.names.as_deref())?, layout)
}

/// [`read_joint_as`] on bytes already in memory.
pub fn read_joint_bytes_as(
    path: &Path,
    bytes: &[u8],
    layout: &Layout,
) -> Result<Loaded, CalibError> {
    joint_of(Table::parse(path, bytes, layout.names.as_deref())?, layout)
}

/// The joint stream of a table read in `layout`.
fn joint_of(table: Table, layout: &Layout) -> Result<Loaded, CalibError> {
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
    let table = Table::read(path, layout.names.as_deref())?;
    signal_of(table, kind, hall_background_mt, layout)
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
    signal_of(table, kind, hall_background_mt, layout)
}

/// The signal of a sensor kind from a table read in `layout`.
fn signal_of(
    table: Table,
    kind: SensorKind,
    hall_background_mt: [f64; 3],
    layout: &Layout,
) -> Result<Loaded, CalibError> {
    let time = layout.time();
    let t = table.column(
        &[time],
        &format!("every signal file needs a `{time}` column"),
        ColumnRole::Time,
    )?;
    let unit = layout.time_unit;
    // A signal that is one column of the file, as it stands.
    let one_column = |table: Table, name: &str, hint: String| {
        let v = table.column(&[name], &hint, ColumnRole::Values)?;
        table.series("signal", unit, &[], |row| Ok((row[t], row[v])))
    };
    match kind {
        SensorKind::Inductive => {
            let name = layout
                .values("an inductive signal", &[1])?
                .map_or("value", |v| v[0].as_str());
            one_column(
                table,
                name,
                format!("an inductive signal is `{time},{name}`"),
            )
        }
        SensorKind::Hall => {
            let names = layout.values("a Hall signal", &[1, 3])?;
            let magnitude = match names {
                Some([b]) => Some(b.as_str()),
                Some(_) => None,
                None => table.find("b_mT").map(|_| "b_mT"),
            };
            if let Some(b) = magnitude {
                return one_column(table, b, format!("a Hall signal is `{time},{b}`"));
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
            one_column(
                table,
                y_name,
                format!("an EM signal is `{time},x_mm,{y_name},z_mm` (y is used)"),
            )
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
    delimiter_of(path, first_line(text.as_bytes()))
}

/// The first line of a text that is neither blank nor a comment, trimmed
/// (`""` when there is none).
fn first_line(bytes: &[u8]) -> &str {
    bytes
        .split(|&b| b == b'\n')
        .map(|l| std::str::from_utf8(l).unwrap_or("").trim())
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .unwrap_or("")
}

/// [`delimiter`] of a text whose first line is `first`.
fn delimiter_of(path: &Path, first: &str) -> Result<u8, CalibError> {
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

/// Bytes a recording file is read in: its rows are much shorter, and the
/// next file's block takes the memory this one's freed, so reading
/// touches about four fresh pages instead of a page per 4 KiB of text.
const BLOCK_BYTES: usize = 16 * 1024;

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

/// Which tokenizer [`Table::parse_with`] may use (the tests compare them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Tokenizer {
    /// Plain lines split by hand when the file allows it, else `csv`.
    Fastest,
    /// Always the `csv` reader.
    #[cfg_attr(not(test), allow(dead_code))]
    Csv,
}

/// What the reader needs to know of a file's bytes before it splits them,
/// from one pass over them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct ByteScan {
    /// Line feeds.
    line_feeds: usize,
    /// Whether any byte is NUL.
    nul: bool,
    /// Whether every byte is ASCII.
    ascii: bool,
    /// Whether any byte is a double quote.
    quote: bool,
    /// Whether any byte is a carriage return.
    carriage_return: bool,
}

impl ByteScan {
    /// One pass, 64 bytes at a time with byte-wide counters and flags: the
    /// compiler turns each block into a few vector instructions (separate
    /// `contains` and `count` passes cost about 8 instructions per byte of
    /// a recording, a fifth of reading it).
    fn of(bytes: &[u8]) -> Self {
        const NUL: u8 = 1;
        const QUOTE: u8 = 2;
        const CR: u8 = 4;
        let flags_of = |b: u8| {
            (u8::from(b == 0) * NUL)
                | (u8::from(b == b'"') * QUOTE)
                | (u8::from(b == b'\r') * CR)
                | (b & 0x80)
        };
        let (mut line_feeds, mut flags) = (0usize, 0u8);
        let mut blocks = bytes.chunks_exact(64);
        for block in &mut blocks {
            let mut count = 0u8;
            let mut block_flags = 0u8;
            for &b in block {
                count += u8::from(b == b'\n');
                block_flags |= flags_of(b);
            }
            line_feeds += usize::from(count);
            flags |= block_flags;
        }
        for &b in blocks.remainder() {
            line_feeds += usize::from(b == b'\n');
            flags |= flags_of(b);
        }
        Self {
            line_feeds,
            nul: flags & NUL != 0,
            ascii: flags & 0x80 == 0,
            quote: flags & QUOTE != 0,
            carriage_return: flags & CR != 0,
        }
    }

    /// Whether every line of an ASCII text is one record: no quotes (which
    /// may hold delimiters or line breaks) and no carriage return but before
    /// a line feed (a lone one ends a record for `csv`).
    fn plain_lines(&self, bytes: &[u8]) -> bool {
        self.ascii
            && !self.quote
            && (!self.carriage_return
                || bytes
                    .iter()
                    .enumerate()
                    .filter(|(_, &b)| b == b'\r')
                    .all(|(i, _)| bytes.get(i + 1) == Some(&b'\n')))
    }
}

/// Whether the row loop passes over a line (its line break removed):
/// blank, or a comment from its first byte on. Other lines are records,
/// even when [`first_line`] skips them (whitespace, an indented comment).
fn passed_over(text: &[u8]) -> bool {
    text.is_empty() || text[0] == b'#'
}

/// Bytes of `bytes` up to and including its first line feed (all of them
/// when there is none).
fn line_len(bytes: &[u8]) -> usize {
    bytes
        .iter()
        .position(|&b| b == b'\n')
        .map_or(bytes.len(), |k| k + 1)
}

/// Where the record that `csv` places at byte `at` starts: after the
/// blank and comment lines it skipped.
fn record_start(bytes: &[u8], mut at: usize) -> usize {
    loop {
        while at < bytes.len() && matches!(bytes[at], b'\r' | b'\n') {
            at += 1;
        }
        if bytes.get(at) != Some(&b'#') {
            return at;
        }
        at += line_len(&bytes[at..]);
    }
}

/// The records of a table as they are read: the header decided by the
/// first, data rows parsed into one buffer.
struct Rows<'a, 'n> {
    path: &'a Path,
    names: Option<&'n [String]>,
    header: Option<Vec<String>>,
    lines: Vec<u64>,
    values: Vec<f64>,
    warnings: Vec<String>,
    /// A row that did not parse: an error unless it is the last one of a
    /// file without a final newline (a recorder killed mid-write), which
    /// is known once the next record comes or the file ends.
    bad: Option<(u64, String)>,
}

impl<'a, 'n> Rows<'a, 'n> {
    fn new(path: &'a Path, names: Option<&'n [String]>) -> Self {
        Self {
            path,
            names,
            header: None,
            lines: Vec::new(),
            values: Vec::new(),
            warnings: Vec::new(),
            bad: None,
        }
    }

    fn record(&mut self, line: u64, fields: &[&[u8]]) -> Result<(), CalibError> {
        let header = match &self.header {
            Some(h) => h,
            None => {
                // The first record: a header, or (with names given) data or
                // a header to replace.
                let Some(names) = self.names else {
                    let header: Vec<String> = fields.iter().map(|f| field(f).to_string()).collect();
                    // A first row that is all numbers is data: the header is missing.
                    if header.iter().all(|f| f.parse::<f64>().is_ok()) {
                        return Err(CalibError::NoHeader {
                            path: self.path.to_path_buf(),
                            first: header.join(","),
                        });
                    }
                    self.header = Some(header);
                    return Ok(());
                };
                self.header = Some(names.to_vec());
                if fields.iter().all(|f| field(f).parse::<f64>().is_err()) {
                    self.warnings.push(format!(
                        "{}: replaced its header row ({}) by the given column names ({})",
                        self.path.display(),
                        fields
                            .iter()
                            .map(|f| field(f))
                            .collect::<Vec<_>>()
                            .join(","),
                        names.join(",")
                    ));
                    return Ok(());
                }
                self.header.as_ref().expect("just set")
            }
        };
        if let Some((line, detail)) = self.bad.take() {
            return Err(CalibError::BadRow {
                path: self.path.to_path_buf(),
                line,
                detail,
            });
        }
        let width = header.len();
        if fields.len() < width {
            let whose = if self.names.is_some() {
                format!("{} fields, {width} column names were given", fields.len())
            } else {
                format!("{} fields, the header has {width}", fields.len())
            };
            self.bad = Some((line, whose));
            return Ok(());
        }
        let start = self.values.len();
        for f in &fields[..width] {
            let f = field(f);
            match f.parse::<f64>() {
                Ok(x) => self.values.push(x),
                Err(_) => {
                    self.values.truncate(start);
                    self.bad = Some((line, not_a_number(f)));
                    return Ok(());
                }
            }
        }
        self.lines.push(line);
        Ok(())
    }

    /// A data row of plain numbers at the start of `text` (the rest of the
    /// file), parsed without splitting it first; returns the bytes it took,
    /// its line break included. `None` (nothing taken) when the header is
    /// not known yet, a row before was bad, or the line is not `width`
    /// numbers each followed by the delimiter or the end of the line:
    /// [`Rows::record`] then reads it (and words what is wrong with it).
    fn plain_row(&mut self, line: u64, text: &[u8], delim: u8) -> Option<usize> {
        let (Some(header), None) = (&self.header, &self.bad) else {
            return None;
        };
        let width = header.len();
        if width == 0 {
            // No columns (given as none): nothing to take from the line.
            return None;
        }
        let start = self.values.len();
        let refuse = |values: &mut Vec<f64>| {
            values.truncate(start);
            None
        };
        let mut at = 0;
        for column in 0..width {
            let rest = &text[at..];
            let (x, len) = match decimal::parse_prefix(rest) {
                Some(parsed) => parsed,
                None => {
                    // Not a plain decimal (inf, many digits, spaces): the
                    // field as a whole, parsed as everywhere else.
                    let len = rest
                        .iter()
                        .position(|&b| b == delim || b == b'\n')
                        .unwrap_or(rest.len());
                    match field(&rest[..len]).parse::<f64>() {
                        Ok(x) => (x, len),
                        Err(_) => return refuse(&mut self.values),
                    }
                }
            };
            self.values.push(x);
            at += len;
            let last = column + 1 == width;
            match text.get(at) {
                Some(&b) if b == delim && !last => at += 1,
                Some(&b) if b == delim => {
                    // Extra columns: not read.
                    at += line_len(&text[at..]);
                }
                Some(b'\n') if last => at += 1,
                Some(b'\r') if last && text.get(at + 1) == Some(&b'\n') => at += 2,
                None if last => {}
                _ => return refuse(&mut self.values),
            }
        }
        self.lines.push(line);
        Some(at)
    }

    /// Room for the rows of a file of `bytes` bytes and about `lines`
    /// lines, each as wide as the given names or the file's first line
    /// `first` split at `delim`: one allocation each, of about the final
    /// size. A recording has thousands of rows, and growing buffers copy
    /// and touch fresh pages again and again (what a short process mostly
    /// pays for). Bounded by the file's size (a row takes two bytes at
    /// least, something and its line break, and a value a digit and a
    /// delimiter), whatever its header claims.
    ///
    /// Only room: a reservation the allocator refuses (an estimate from a
    /// sparse or preallocated file's size) is left to the buffers' growth.
    fn reserve(&mut self, lines: usize, first: &str, delim: u8, bytes: usize) {
        let width = self
            .names
            .map_or(first.split(delim as char).count(), <[String]>::len);
        let rows = lines.min(bytes / 2 + 1);
        let _ = self.lines.try_reserve(rows);
        let _ = self
            .values
            .try_reserve(rows.saturating_mul(width).min(bytes / 2 + width));
    }

    /// Every line of `region`, whole lines of a file whose lines are all
    /// records ([`ByteScan::plain_lines`]), split by hand: every delimiter
    /// separates fields, as the csv reader would split them, without its
    /// state machine (reading was half of a whole `ctcr calibrate`).
    /// `line` is the number of the line before the region's first, and is
    /// left at its last.
    fn plain_region(&mut self, region: &[u8], delim: u8, line: &mut u64) -> Result<(), CalibError> {
        let mut fields: Vec<&[u8]> = Vec::new();
        let mut at = 0;
        while at < region.len() {
            *line += 1;
            if let Some(taken) = self.plain_row(*line, &region[at..], delim) {
                at += taken;
                continue;
            }
            let text = &region[at..at + line_len(&region[at..])];
            at += text.len();
            let text = text.strip_suffix(b"\n").unwrap_or(text);
            let text = text.strip_suffix(b"\r").unwrap_or(text);
            if passed_over(text) {
                continue;
            }
            fields.clear();
            fields.extend(text.split(|&b| b == delim));
            self.record(*line, &fields)?;
        }
        Ok(())
    }

    /// The table, once every record has been read; `ends_with_newline`
    /// says whether the file's last byte is a line feed (a bad last row
    /// without one is a truncated write, dropped with a warning).
    fn finish(mut self, ends_with_newline: bool) -> Result<Table<'a>, CalibError> {
        // Given names stand even for a file without records (its columns
        // are then checked before its emptiness, as for any other file).
        let Some(header) = self.header.or_else(|| self.names.map(<[String]>::to_vec)) else {
            return Err(CalibError::Empty {
                path: self.path.to_path_buf(),
            });
        };
        if let Some((line, detail)) = self.bad {
            if ends_with_newline {
                return Err(CalibError::BadRow {
                    path: self.path.to_path_buf(),
                    line,
                    detail,
                });
            }
            self.warnings.push(format!(
                "{}: dropped the truncated last line {line} ({detail})",
                self.path.display()
            ));
        }
        Ok(Table {
            path: self.path,
            header,
            names_given: self.names.is_some(),
            lines: self.lines,
            values: self.values,
            warnings: self.warnings,
        })
    }
}

impl<'a> Table<'a> {
    fn row(&self, k: usize) -> &[f64] {
        let width = self.header.len();
        &self.values[k * width..(k + 1) * width]
    }

    fn parse(path: &'a Path, bytes: &[u8], names: Option<&[String]>) -> Result<Self, CalibError> {
        Self::parse_with(path, bytes, names, Tokenizer::Fastest)
    }

    /// [`Table::parse`] of the file at `path`, read in blocks of
    /// [`BLOCK_BYTES`].
    fn read(path: &'a Path, names: Option<&[String]>) -> Result<Self, CalibError> {
        Self::read_in_blocks(path, names, BLOCK_BYTES)
    }

    /// [`Table::read`] in blocks of `block` bytes (the tests read with
    /// blocks of a few bytes, to cut rows and numbers at every place).
    ///
    /// Only one block of the file's text is in memory at a time: a whole
    /// copy would cost a recording's process as many fresh pages as its
    /// parsed numbers do. A file that is not plain lines of text, or that
    /// the block reader finds anything wrong with, is read again whole by
    /// [`Table::parse`], so every outcome (the rows, the warnings, the
    /// error and its wording) is the one the in-memory reader gives.
    fn read_in_blocks(
        path: &'a Path,
        names: Option<&[String]>,
        block: usize,
    ) -> Result<Self, CalibError> {
        let streamed = std::fs::File::open(path)
            .ok()
            .and_then(|file| Self::stream(path, file, names, block).ok().flatten());
        match streamed {
            Some(table) => Ok(table),
            None => Self::parse(path, &read_bytes(path)?, names),
        }
    }

    /// The plain-lines reader of [`Table::parse_with`] over `file`, one
    /// block at a time, each block cut after its last line feed (and grown
    /// for a line longer than itself). `Ok(None)`, before anything is read,
    /// for what is not a regular file (a pipe can be read only once), and
    /// for a file the in-memory reader has to decide on: not plain ASCII
    /// lines (quotes, a lone carriage return, NUL or non-ASCII bytes),
    /// nothing but whitespace, or a record in a block before the line that
    /// decides the delimiter.
    fn stream(
        path: &'a Path,
        mut file: std::fs::File,
        names: Option<&[String]>,
        block: usize,
    ) -> Result<Option<Self>, CalibError> {
        use std::io::Read;
        let io = |source| CalibError::Io {
            path: path.to_path_buf(),
            source,
        };
        let meta = file.metadata().map_err(io)?;
        if !meta.is_file() {
            return Ok(None);
        }
        let size = meta.len() as usize;
        let mut buf = vec![0u8; block.max(1)];
        let (mut filled, mut eof) = (0, false);
        let mut rows = Rows::new(path, names);
        // The delimiter, from the first line that is neither blank nor a
        // comment (until then no line is split).
        let mut delim: Option<u8> = None;
        let (mut line, mut blank, mut last_byte) = (0u64, true, None);
        loop {
            while filled < buf.len() && !eof {
                match file.read(&mut buf[filled..]) {
                    Ok(0) => eof = true,
                    Ok(n) => filled += n,
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                    Err(e) => return Err(io(e)),
                }
            }
            let end = if eof {
                filled
            } else {
                match buf[..filled].iter().rposition(|&b| b == b'\n') {
                    Some(k) => k + 1,
                    None => {
                        buf.resize(2 * buf.len(), 0);
                        continue;
                    }
                }
            };
            let region = &buf[..end];
            if !region.is_empty() {
                let scan = ByteScan::of(region);
                if scan.nul || !scan.plain_lines(region) {
                    return Ok(None);
                }
                if blank {
                    blank = region.iter().all(u8::is_ascii_whitespace);
                }
                last_byte = region.last().copied();
                if delim.is_none() {
                    let first = first_line(region);
                    let record = |l: &[u8]| !passed_over(l.strip_suffix(b"\r").unwrap_or(l));
                    if first.is_empty() && region.split(|&b| b == b'\n').any(record) {
                        // A record before any line that decides the
                        // delimiter (whitespace with a tab in it, an
                        // indented comment): the whole file decides it.
                        return Ok(None);
                    }
                    if !first.is_empty() {
                        let d = delimiter_of(path, first)?;
                        delim = Some(d);
                        // The file's lines, estimated from this block's.
                        let lines = size.saturating_mul(scan.line_feeds + 1) / region.len() + 64;
                        rows.reserve(lines, first, d, size);
                    }
                }
                // Until the delimiter is known the region holds only lines
                // the row loop passes over, which are not split.
                rows.plain_region(region, delim.unwrap_or(b','), &mut line)?;
            }
            buf.copy_within(end..filled, 0);
            filled -= end;
            if eof {
                break;
            }
        }
        if blank {
            return Ok(None);
        }
        rows.finish(last_byte == Some(b'\n')).map(Some)
    }

    fn parse_with(
        path: &'a Path,
        bytes: &[u8],
        names: Option<&[String]>,
        tokenizer: Tokenizer,
    ) -> Result<Self, CalibError> {
        if bytes.iter().all(|b| b.is_ascii_whitespace()) {
            return Err(CalibError::Empty {
                path: path.to_path_buf(),
            });
        }
        let scan = ByteScan::of(bytes);
        if scan.nul {
            return Err(CalibError::NotText {
                path: path.to_path_buf(),
                detail: "it contains NUL bytes".into(),
            });
        }
        if !scan.ascii {
            std::str::from_utf8(bytes).map_err(|e| CalibError::NotText {
                path: path.to_path_buf(),
                detail: format!("invalid UTF-8 at byte {}", e.valid_up_to()),
            })?;
        }
        let first = first_line(bytes);
        let delim = delimiter_of(path, first)?;
        let mut rows = Rows::new(path, names);
        rows.reserve(scan.line_feeds + 1, first, delim, bytes.len());
        if tokenizer == Tokenizer::Fastest && scan.plain_lines(bytes) {
            rows.plain_region(bytes, delim, &mut 0)?;
        } else {
            let mut reader = csv::ReaderBuilder::new()
                .comment(Some(b'#'))
                .delimiter(delim)
                .has_headers(false)
                .flexible(true)
                .from_reader(bytes);
            let mut rec = csv::ByteRecord::new();
            // Line numbers from the records' byte offsets: the reader's own
            // (like its offsets) counts from the end of the previous record,
            // before the blank and comment lines it skipped.
            let (mut counted_to, mut line) = (0usize, 1u64);
            while reader
                .read_byte_record(&mut rec)
                .map_err(|e| CalibError::NotText {
                    path: path.to_path_buf(),
                    detail: e.to_string(),
                })?
            {
                let at = record_start(
                    bytes,
                    rec.position().map_or(counted_to, |p| p.byte() as usize),
                );
                line += bytes[counted_to..at]
                    .iter()
                    .filter(|&&b| b == b'\n')
                    .count() as u64;
                counted_to = at;
                let fields: Vec<&[u8]> = rec.iter().collect();
                rows.record(line, &fields)?;
            }
        }
        rows.finish(bytes.ends_with(b"\n"))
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
        let mut time_s = Vec::with_capacity(self.lines.len());
        let mut value = Vec::with_capacity(self.lines.len());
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
            time_s.push(t);
            value.push(v);
        }
        if time_s.is_empty() {
            return Err(CalibError::Empty {
                path: self.path.to_path_buf(),
            });
        }
        let (series, kept, mut w) =
            TimeSeries::repair(&format!("{} ({name})", self.path.display()), time_s, value);
        let columns = raw
            .iter()
            .map(|&c| match &kept {
                None => (0..self.lines.len()).map(|k| self.row(k)[c]).collect(),
                Some(kept) => kept.iter().map(|&k| self.row(k)[c]).collect(),
            })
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

    /// A Hall signal's raw axes go along with the magnitude sample for
    /// sample: as the file has them when its rows are in time order, and
    /// in the repaired order when rows were sorted or a duplicate dropped.
    #[test]
    fn hall_axes_follow_the_repaired_series() {
        let axes = vec![
            vec![3.0, 0.0, 1.0],
            vec![4.0, 0.0, 0.0],
            vec![0.0, 2.0, 0.0],
        ];
        let in_order = b"time_s,bx_mT,by_mT,bz_mT\n0.0,3,4,0\n0.1,0,0,2\n0.2,1,0,0\n";
        let l = read_signal_bytes(p(), in_order, SensorKind::Hall).unwrap();
        assert_eq!(l.series.value, vec![5.0, 2.0, 1.0]);
        assert_eq!(l.columns, axes);
        let repaired = b"time_s,bx_mT,by_mT,bz_mT\n0.2,1,0,0\n0.0,3,4,0\n0.1,0,0,2\n0.1,9,9,9\n";
        let l = read_signal_bytes(p(), repaired, SensorKind::Hall).unwrap();
        assert_eq!(l.series.time_s, vec![0.0, 0.1, 0.2]);
        assert_eq!(l.series.value, vec![5.0, 2.0, 1.0]);
        assert_eq!(l.columns, axes);
        assert_eq!(l.warnings.len(), 2, "{:?}", l.warnings);
    }

    #[test]
    fn truncated_last_line_is_dropped_with_a_warning() {
        let csv = b"time_s,alpha_deg\n0,1\n1,2\n2,";
        let l = read_joint_bytes(p(), csv).unwrap();
        assert_eq!(l.series.len(), 2);
        assert_eq!(l.warnings.len(), 1);
    }

    /// Files with comments, blank and whitespace lines, CRLF endings, tabs,
    /// ragged rows, a truncated last line, quoted fields, numbers of every
    /// form and bytes that are not ASCII.
    const FILES: &[&[u8]] = &[
        b"time_s,alpha_deg\n0,1\n1,2\n",
        b"# bench 1\ntime_s,alpha_deg\n0,1\n1,2\n",
        b"\ntime_s,alpha_deg\n0,1\n\n1,2\n\n",
        b"time_s,alpha_deg\n# mid\n0,1\n1,2\n",
        b"time_s,alpha_deg\r\n0,1\r\n1,2\r\n",
        b"time_s\talpha_deg\n 0 \t 1 \n1\t2\n",
        b"time_s,alpha_deg,extra\n0,1,x\n1,2,3,4\n",
        b"time_s,alpha_deg\n0,1\n1\n2,3\n",
        b"time_s,alpha_deg\n0,1\n1,2\n2,",
        b"time_s,alpha_deg\n0,1\n1,2\n   \n",
        b"time_s,alpha_deg\n0,1\n1,2,\n",
        b"0,1\n1,2\n",
        b"t,a\n0,1\n1,2\n",
        b"# only a comment\n",
        b"\"time_s\",\"alpha_deg\"\n0,1\n\"1\",2\n",
        b"time_s,alpha_deg\r0,1\r1,2\r",
        b"time_s,alpha_deg\n\n# c\n\n0,1\n\n#d\n\"1\",2\nx,3\n",
        b"time_s,alpha_deg\n1e-3,-0.5\n2E+2,inf\n",
        b"time_s,alpha_deg\n 1 ,2 \n1.00000000000000000000001,-3\n4,5x\n",
        b"time_s,alpha_deg\n1,2\n3,1e\n",
        b"time_s,alpha_deg\n.5,+1\n1.,-0\n1e5,1E-3\n",
        b"time_s,alpha_deg\n0,1\n1,2\r",
        b"\xef\xbb\xbftime_s,alpha_deg\n0,1\n1,2\n",
        b"# \xc2\xb0 degrees\ntime_s,alpha_deg\n0,1\n1,2\n",
        b"time_s,alpha_deg,x\n0,1,2\n1,2,3\n",
        b"time_s\n0\n1\n",
    ];

    /// Every way of giving column names: none, as many as the file has,
    /// one more, and none at all.
    fn name_sets() -> [Option<Vec<String>>; 4] {
        let names = |n: &[&str]| Some(n.iter().map(|s| s.to_string()).collect());
        [
            None,
            names(&["time_s", "alpha_deg"]),
            names(&["time_s", "alpha_deg", "x"]),
            Some(Vec::new()),
        ]
    }

    /// Two readings of a file give the same table (header, rows bit for
    /// bit, line numbers, warnings) or the same error.
    fn assert_same(a: Result<Table, CalibError>, b: Result<Table, CalibError>, what: &str) {
        match (a, b) {
            (Ok(a), Ok(b)) => {
                assert_eq!(a.header, b.header, "{what}");
                assert_eq!(a.lines, b.lines, "{what}");
                let bits = |t: &Table| t.values.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&a), bits(&b), "{what}");
                assert_eq!(a.warnings, b.warnings, "{what}");
            }
            (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string(), "{what}"),
            (a, b) => panic!("{what}: {:?} against {:?}", a.err(), b.err()),
        }
    }

    /// The hand split of plain lines reads every file exactly as the
    /// `csv` reader does (quoted fields take the `csv` path).
    #[test]
    fn the_fast_tokenizer_reads_files_as_the_csv_reader_does() {
        for bytes in FILES {
            for names in &name_sets() {
                let names = names.as_deref();
                let fast = Table::parse_with(p(), bytes, names, Tokenizer::Fastest);
                let csv = Table::parse_with(p(), bytes, names, Tokenizer::Csv);
                assert_same(fast, csv, &String::from_utf8_lossy(bytes));
            }
        }
    }

    /// A file read block by block is read as the whole of it in memory,
    /// with blocks that cut it anywhere: inside numbers, between a
    /// carriage return and its line feed, lines longer than a block (which
    /// grows), and a file of many blocks. Files of plain lines are read in
    /// blocks; the others (quotes, lone carriage returns, non-ASCII bytes,
    /// NUL, nothing but whitespace) are handed to the in-memory reader.
    #[test]
    fn files_read_in_blocks_read_as_in_memory() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("joint.csv");
        let mut long = b"# a recording of many blocks\ntime_s,alpha_deg,extra\n".to_vec();
        for k in 0..3000 {
            long.extend(format!("{}.{k:07},{},{k}\n", 1_700_000_000 + k, -0.5 * k as f64).bytes());
            if k % 700 == 0 {
                long.extend(b"\n# a note\n");
            }
        }
        let mut files: Vec<&[u8]> = FILES.to_vec();
        files.extend([
            &long[..],
            b"",
            b"  \n\t\n",
            b"time_s,alpha_deg\n0,1\n\x00\n",
            b"time_s,alpha_deg\n0,1\n1,2",
            b"time_s,alpha_deg\n0,1\n1,2\r\n2,",
            // Lines before the one that decides the delimiter: spaces, a
            // tab (a spreadsheet's empty row), indented comments with a tab
            // or a comma in them.
            b"  \n# c\ntime_s\talpha_deg\n0\t1\n",
            b"\t\n0\t1\n",
            b"  # a\tb\n0\t1\n1\t2\n",
            b"  # bench 3, run 2\n0\t1\n1\t2\n",
        ]);
        for bytes in &files {
            std::fs::write(&path, bytes).unwrap();
            let what = String::from_utf8_lossy(bytes);
            for names in &name_sets() {
                let names = names.as_deref();
                let whole = Table::parse(&path, bytes, names);
                for block in [1, 2, 3, 5, 8, 13, 64, 1000, BLOCK_BYTES] {
                    let blocks = Table::read_in_blocks(&path, names, block);
                    assert_same(
                        blocks,
                        Table::parse(&path, bytes, names),
                        &format!("{what} in blocks of {block}"),
                    );
                }
                let scan = ByteScan::of(bytes);
                let plain = scan.plain_lines(bytes)
                    && !scan.nul
                    && !bytes.iter().all(u8::is_ascii_whitespace);
                // Every plain file of the corpus fits one block, and is read
                // by the block reader; so is the long one in blocks of 7.
                if let (true, Ok(_)) = (plain, &whole) {
                    for block in [BLOCK_BYTES, 7]
                        .into_iter()
                        .take(1 + usize::from(bytes.len() > 10_000))
                    {
                        let file = std::fs::File::open(&path).unwrap();
                        let streamed = Table::stream(&path, file, names, block).unwrap();
                        assert!(streamed.is_some(), "{what}: not read in blocks of {block}");
                    }
                }
            }
        }
        for bytes in [
            &b"\"t\",a\n0,1\n"[..],
            b"t,a\r0,1\r",
            b"# \xc2\xb0\nt,a\n0,1\n",
            b"t,a\n0,\x00\n",
            b" \n",
        ] {
            std::fs::write(&path, bytes).unwrap();
            let file = std::fs::File::open(&path).unwrap();
            let streamed = Table::stream(&path, file, None, 4).unwrap();
            assert!(streamed.is_none(), "{}", String::from_utf8_lossy(bytes));
        }
        let missing = dir.path().join("missing.csv");
        let e = Table::read(&missing, None).err().expect("no such file");
        assert!(matches!(e, CalibError::Io { .. }), "{e}");
        // Not a regular file: not streamed, and read whole it is refused.
        let file = std::fs::File::open(dir.path()).unwrap();
        assert!(Table::stream(dir.path(), file, None, 4).unwrap().is_none());
        let e = Table::read(dir.path(), None).err().expect("a directory");
        assert!(matches!(e, CalibError::Io { .. }), "{e}");
    }

    /// A reservation is room only: bounded by the file's size, and one the
    /// allocator refuses (an estimate from a sparse file's size) is left
    /// to growth instead of aborting the process.
    #[test]
    fn reservations_are_bounded_and_never_abort() {
        let mut rows = Rows::new(p(), None);
        rows.reserve(1 << 40, "time_s,alpha_deg", b',', 1000);
        assert!(
            rows.lines.capacity() <= 501 + 64,
            "{}",
            rows.lines.capacity()
        );
        assert!(
            rows.values.capacity() <= 502 + 64,
            "{}",
            rows.values.capacity()
        );
        let mut rows = Rows::new(p(), None);
        rows.reserve(usize::MAX / 4, "t,a,b,c", b',', usize::MAX / 4);
        assert!(rows.lines.capacity() < 1 << 40);
    }

    /// The one-pass scan says of every buffer what the separate passes
    /// say (`count`, `contains`, `is_ascii`): buffers of every length
    /// around the 64-byte blocks, with each special byte placed before,
    /// inside and after a block boundary, and more than 255 line feeds in
    /// a row (the per-block counter is one byte).
    #[test]
    fn the_byte_scan_agrees_with_separate_passes() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut next = || rng.gen::<u64>();
        let mut buffers: Vec<Vec<u8>> = vec![vec![b'\n'; 1000], Vec::new()];
        for len in [1, 2, 63, 64, 65, 127, 128, 129, 200, 1000] {
            for special in [0u8, b'"', b'\r', b'\n', 0x80, 0xff, b'7'] {
                for at in [0, len / 2, len - 1] {
                    let mut b: Vec<u8> = (0..len).map(|_| b'0' + (next() % 10) as u8).collect();
                    b[at] = special;
                    buffers.push(b);
                }
            }
            buffers.push((0..len).map(|_| (next() % 256) as u8).collect());
        }
        for b in &buffers {
            let scan = ByteScan::of(b);
            let expected = ByteScan {
                line_feeds: b.iter().filter(|&&c| c == b'\n').count(),
                nul: b.contains(&0),
                ascii: b.is_ascii(),
                quote: b.contains(&b'"'),
                carriage_return: b.contains(&b'\r'),
            };
            assert_eq!(scan, expected, "{b:?}");
        }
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
