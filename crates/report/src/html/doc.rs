//! The HTML document: escaping, tables, call-outs, figures and the page with
//! its inline style sheet. Text that comes from files (robot names, notes,
//! warnings, bench text) only ever enters the page through [`Html::text`].

use std::fmt::Write as _;

/// A piece of HTML that is safe to place in a page: either escaped text or
/// markup this module built.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Html(String);

impl Html {
    /// `s` as text: `&`, `<`, `>`, `"` and `'` escaped.
    pub(crate) fn text(s: impl AsRef<str>) -> Self {
        Html(escape(s.as_ref()))
    }

    /// Markup built by this crate (never text from a file).
    pub(crate) fn raw(s: impl Into<String>) -> Self {
        Html(s.into())
    }

    /// The markup.
    pub(crate) fn as_str(&self) -> &str {
        &self.0
    }

    /// Appends `other`.
    pub(crate) fn push(&mut self, other: Html) {
        self.0.push_str(&other.0);
    }

    /// `<tag>inner</tag>` with an optional class.
    pub(crate) fn wrap(tag: &str, class: Option<&str>, inner: Html) -> Self {
        match class {
            Some(c) => Html(format!("<{tag} class=\"{c}\">{}</{tag}>", inner.0)),
            None => Html(format!("<{tag}>{}</{tag}>", inner.0)),
        }
    }

    /// A paragraph of text.
    pub(crate) fn para(s: impl AsRef<str>) -> Self {
        Self::wrap("p", None, Self::text(s))
    }
}

impl From<&str> for Html {
    fn from(s: &str) -> Self {
        Html::text(s)
    }
}

impl From<String> for Html {
    fn from(s: String) -> Self {
        Html::text(s)
    }
}

/// `s` with the five characters that are markup in HTML text and attribute
/// values replaced by character references.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A table with a header row; cells are HTML.
pub(crate) struct Table {
    head: Vec<Html>,
    rows: Vec<Vec<Html>>,
    class: &'static str,
}

impl Table {
    /// A table with these column headings (text).
    pub(crate) fn new(head: &[&str]) -> Self {
        Self {
            head: head.iter().map(Html::text).collect(),
            rows: Vec::new(),
            class: "data",
        }
    }

    /// A two-column key/value table.
    pub(crate) fn keys() -> Self {
        Self {
            head: Vec::new(),
            rows: Vec::new(),
            class: "keys",
        }
    }

    /// Adds a row.
    pub(crate) fn row(&mut self, cells: Vec<Html>) -> &mut Self {
        self.rows.push(cells);
        self
    }

    /// Adds a key/value row (both text or HTML).
    pub(crate) fn kv(&mut self, key: impl Into<Html>, value: impl Into<Html>) -> &mut Self {
        self.rows.push(vec![key.into(), value.into()]);
        self
    }

    /// The table's markup.
    pub(crate) fn html(&self) -> Html {
        let mut s = format!("<table class=\"{}\">", self.class);
        if !self.head.is_empty() {
            s.push_str("<thead><tr>");
            for h in &self.head {
                let _ = write!(s, "<th>{}</th>", h.as_str());
            }
            s.push_str("</tr></thead>");
        }
        s.push_str("<tbody>");
        for r in &self.rows {
            s.push_str("<tr>");
            for (k, c) in r.iter().enumerate() {
                if self.class == "keys" && k == 0 {
                    let _ = write!(s, "<th scope=\"row\">{}</th>", c.as_str());
                } else {
                    let _ = write!(s, "<td>{}</td>", c.as_str());
                }
            }
            s.push_str("</tr>");
        }
        s.push_str("</tbody></table>");
        Html(s)
    }
}

/// How loud a call-out is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Level {
    /// Something failed or is unusable.
    Error,
    /// Something to check.
    Warning,
    /// For information.
    Note,
}

/// A boxed list of messages (text), titled; nothing when `items` is empty.
pub(crate) fn callout(level: Level, title: &str, items: &[String]) -> Html {
    if items.is_empty() {
        return Html::default();
    }
    let class = match level {
        Level::Error => "callout error",
        Level::Warning => "callout warning",
        Level::Note => "callout note",
    };
    let mut s = format!(
        "<div class=\"{class}\" role=\"note\"><strong>{}</strong><ul>",
        escape(title)
    );
    for i in items {
        let _ = write!(s, "<li>{}</li>", escape(i));
    }
    s.push_str("</ul></div>");
    Html(s)
}

/// Preformatted text (a file's contents).
pub(crate) fn pre(text: &str) -> Html {
    Html(format!("<pre>{}</pre>", escape(text)))
}

/// A figure: one inline SVG and its caption (text). The SVG's XML
/// namespace declaration is dropped: the HTML parser puts `<svg>` in the
/// SVG namespace itself, and the page then names no URL at all.
pub(crate) fn figure(svg: &str, caption: &str) -> Html {
    let body = svg
        .trim_start_matches("<?xml version=\"1.0\" encoding=\"UTF-8\"?>")
        .trim()
        .replacen(" xmlns=\"http://www.w3.org/2000/svg\"", "", 1)
        .replacen("<svg ", "<svg role=\"img\" ", 1);
    Html(format!(
        "<figure>{body}<figcaption>{}</figcaption></figure>",
        escape(caption)
    ))
}

/// A figure that could not be drawn: the reason in its place.
pub(crate) fn missing_figure(caption: &str, why: &str) -> Html {
    Html(format!(
        "<figure class=\"missing\"><p>{}</p><figcaption>{}</figcaption></figure>",
        escape(why),
        escape(caption)
    ))
}

/// A section of the page.
pub(crate) struct Section {
    /// Fragment id (letters, digits, '-').
    pub id: String,
    /// Heading text.
    pub title: String,
    /// Body.
    pub body: Html,
}

impl Section {
    /// A section with an id made of ASCII letters, digits and '-'.
    pub(crate) fn new(id: &str, title: impl Into<String>, body: Html) -> Self {
        let id: String = id
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
            .collect();
        Self {
            id,
            title: title.into(),
            body,
        }
    }
}

/// The inline style sheet: light, readable on screen, A4 in print.
const CSS: &str = r#"
:root { color-scheme: light; }
* { box-sizing: border-box; }
body { margin: 0; background: #ffffff; color: #1b1f24;
  font: 15px/1.45 "DejaVu Sans", "Liberation Sans", Arial, Helvetica, sans-serif; }
main { max-width: 1180px; margin: 0 auto; padding: 24px 28px 48px; }
header.title { border-bottom: 3px solid #1f6fb4; margin-bottom: 18px; padding-bottom: 8px; }
header.title h1 { margin: 0 0 4px; font-size: 26px; }
header.title p { margin: 0; color: #4a5561; }
nav.toc { background: #f3f6f9; border: 1px solid #d7dee5; border-radius: 4px;
  padding: 8px 14px; margin: 0 0 18px; }
nav.toc ol { margin: 4px 0; padding-left: 22px; columns: 2; }
nav.toc a { color: #1f5f99; text-decoration: none; }
section { margin: 28px 0; }
h2 { font-size: 21px; border-bottom: 1px solid #c9d3dc; padding-bottom: 3px; margin: 0 0 10px; }
h3 { font-size: 17px; margin: 20px 0 8px; }
h4 { font-size: 15px; margin: 14px 0 6px; color: #33404d; }
table { border-collapse: collapse; margin: 8px 0 14px; font-size: 13.5px; }
table.data th, table.data td { border: 1px solid #c9d3dc; padding: 3px 8px; text-align: right; }
table.data th { background: #eef2f6; text-align: center; }
table.data td:first-child { text-align: left; }
table.keys th { text-align: left; padding: 2px 14px 2px 0; color: #4a5561; font-weight: 600;
  vertical-align: top; }
table.keys td { padding: 2px 0; }
td.num, .num { font-variant-numeric: tabular-nums; }
.callout { border-left: 5px solid; border-radius: 3px; padding: 8px 14px; margin: 10px 0; }
.callout ul { margin: 4px 0 0; padding-left: 20px; }
.callout.error { border-color: #c62828; background: #fdecea; }
.callout.warning { border-color: #e0a100; background: #fff6dc; }
.callout.note { border-color: #1f6fb4; background: #eaf2fb; }
.status-ok { color: #1b7a2f; font-weight: 600; }
.status-bad { color: #b3261e; font-weight: 600; }
figure { margin: 12px 0 18px; }
figure svg { display: block; max-width: 100%; height: auto; border: 1px solid #e1e6eb; }
figcaption { font-size: 13px; color: #4a5561; margin-top: 4px; }
figure.missing p { border: 1px dashed #c62828; padding: 18px; color: #b3261e; margin: 0; }
pre { background: #f6f8fa; border: 1px solid #d7dee5; padding: 8px 10px; font-size: 12.5px;
  overflow-x: auto; white-space: pre-wrap; word-break: break-word; }
code, .hash { font-family: "DejaVu Sans Mono", "Liberation Mono", monospace; font-size: 12px; }
.hash { word-break: break-all; }
footer { margin-top: 36px; color: #6a7683; font-size: 12.5px; border-top: 1px solid #d7dee5;
  padding-top: 6px; }
@page { size: A4; margin: 14mm 12mm; }
@media print {
  body { font-size: 10.5pt; }
  main { max-width: none; padding: 0; }
  nav.toc { display: none; }
  section { break-before: auto; }
  h2, h3, h4 { break-after: avoid; }
  figure, table, .callout { break-inside: avoid; }
  figure svg { border: none; }
  pre { white-space: pre-wrap; }
}
"#;

/// The whole page: title, subtitle (text), a table of contents, the
/// sections, and a footer naming the generator.
pub(crate) fn page(title: &str, subtitle: &str, sections: &[Section]) -> String {
    let mut s = String::with_capacity(1 << 16);
    s.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    s.push_str("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n");
    let _ = writeln!(
        s,
        "<meta name=\"generator\" content=\"ctcr {}\">",
        env!("CARGO_PKG_VERSION")
    );
    let _ = writeln!(s, "<title>{}</title>", escape(title));
    let _ = writeln!(s, "<style>{CSS}</style>\n</head>\n<body>\n<main>");
    let _ = writeln!(
        s,
        "<header class=\"title\"><h1>{}</h1><p>{}</p></header>",
        escape(title),
        escape(subtitle)
    );
    s.push_str("<nav class=\"toc\" aria-label=\"Contents\"><strong>Contents</strong><ol>");
    for sec in sections {
        let _ = write!(
            s,
            "<li><a href=\"#{}\">{}</a></li>",
            sec.id,
            escape(&sec.title)
        );
    }
    s.push_str("</ol></nav>\n");
    for sec in sections {
        let _ = writeln!(
            s,
            "<section id=\"{}\"><h2>{}</h2>\n{}\n</section>",
            sec.id,
            escape(&sec.title),
            sec.body.as_str()
        );
    }
    let _ = writeln!(
        s,
        "<footer>Written by ctcr {}. One self-contained file: figures are inline SVG, nothing is loaded from elsewhere.</footer>",
        env!("CARGO_PKG_VERSION")
    );
    s.push_str("</main>\n</body>\n</html>\n");
    s
}

/// A number with `decimals` decimals, or "–" when it is not finite.
pub(crate) fn num(v: f64, decimals: usize) -> Html {
    if v.is_finite() {
        Html(format!("<span class=\"num\">{v:.decimals$}</span>"))
    } else {
        Html::text("–")
    }
}

/// A signed number with `decimals` decimals, or "–".
pub(crate) fn signed(v: f64, decimals: usize) -> Html {
    if v.is_finite() {
        Html(format!("<span class=\"num\">{v:+.decimals$}</span>"))
    } else {
        Html::text("–")
    }
}

/// A number in scientific notation with 3 significant digits, or "–".
pub(crate) fn sci(v: f64) -> Html {
    if v.is_finite() {
        Html(format!("<span class=\"num\">{v:.2e}</span>"))
    } else {
        Html::text("–")
    }
}

/// An optional value, "–" when absent.
pub(crate) fn opt(v: Option<f64>, f: impl Fn(f64) -> Html) -> Html {
    v.map(f).unwrap_or_else(|| Html::text("–"))
}

/// A Unix time (s) as a UTC date and time, `YYYY-MM-DD hh:mm:ss UTC`, when
/// it lies in 2000..2100 (a bench clock that counts from its own start
/// does not name a date); otherwise `None`.
pub(crate) fn utc(unix_s: f64) -> Option<String> {
    // 2000-01-01 and 2100-01-01 in Unix seconds.
    if !(946_684_800.0..4_102_444_800.0).contains(&unix_s) {
        return None;
    }
    let secs = unix_s.floor() as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    Some(format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    ))
}

/// A duration (s) as "1 h 02 min 03 s", "2 min 05 s" or "4.2 s".
pub(crate) fn duration(s: f64) -> String {
    if !s.is_finite() || s < 0.0 {
        return "unknown".into();
    }
    if s < 60.0 {
        return format!("{s:.1} s");
    }
    let t = s.round() as u64;
    let (h, m, sec) = (t / 3600, t % 3600 / 60, t % 60);
    if h > 0 {
        format!("{h} h {m:02} min {sec:02} s")
    } else {
        format!("{m} min {sec:02} s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Markup characters in text from files are escaped, in text and in
    /// every builder that takes text.
    #[test]
    fn text_from_files_is_escaped_everywhere() {
        let evil = "<script>alert(\"x\")</script> & 'y'";
        let esc = "&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt; &amp; &#39;y&#39;";
        assert_eq!(escape(evil), esc);
        assert_eq!(Html::text(evil).as_str(), esc);
        let mut t = Table::new(&[evil]);
        t.row(vec![Html::text(evil)]);
        let table = t.html();
        assert!(!table.as_str().contains("<script>"));
        assert_eq!(table.as_str().matches(esc).count(), 2);
        let c = callout(Level::Warning, evil, &[evil.to_string()]);
        assert!(!c.as_str().contains("<script>"));
        assert!(!pre(evil).as_str().contains("<script>"));
        assert!(!figure("<svg width=\"1\"></svg>", evil)
            .as_str()
            .contains("<script>"));
        let p = page(evil, evil, &[Section::new("a b", evil, Html::para(evil))]);
        assert!(!p.contains("<script>"), "{p}");
        // Section ids are restricted to safe characters.
        assert!(p.contains("id=\"a-b\""));
    }

    /// An empty call-out list writes nothing.
    #[test]
    fn empty_callouts_write_nothing() {
        assert_eq!(callout(Level::Error, "x", &[]).as_str(), "");
    }

    /// Inline figures drop the namespace URL and keep their viewBox, so the
    /// page refers to no address and the figure scales.
    #[test]
    fn figures_name_no_url() {
        let svg = "<svg width=\"10\" height=\"5\" viewBox=\"0 0 10 5\" xmlns=\"http://www.w3.org/2000/svg\">\n</svg>";
        let f = figure(svg, "cap");
        assert!(!f.as_str().contains("http"));
        assert!(f.as_str().contains("viewBox=\"0 0 10 5\""));
        assert!(f.as_str().starts_with("<figure><svg role=\"img\" "));
    }

    /// The page is one document with its style inline and the print rules
    /// for A4.
    #[test]
    fn page_is_self_contained_with_print_rules() {
        let p = page("t", "s", &[Section::new("x", "X", Html::para("body"))]);
        assert!(p.starts_with("<!DOCTYPE html>"));
        assert!(p.contains("<style>") && p.contains("@media print") && p.contains("size: A4"));
        assert!(!p.contains("<script") && !p.contains("src=") && !p.contains("<link"));
        assert!(p.contains("<a href=\"#x\">X</a>"));
    }

    /// Unix times read as UTC dates (checked against `date -u -d @…`); clocks
    /// that do not count Unix time name no date.
    #[test]
    fn unix_times_read_as_utc_dates() {
        assert_eq!(
            utc(1_700_000_227.9).as_deref(),
            Some("2023-11-14 22:17:07 UTC")
        );
        assert_eq!(
            utc(951_782_400.0).as_deref(),
            Some("2000-02-29 00:00:00 UTC")
        );
        assert_eq!(utc(12.5), None);
        assert_eq!(utc(f64::NAN), None);
        assert_eq!(duration(4.24), "4.2 s");
        assert_eq!(duration(125.0), "2 min 05 s");
        assert_eq!(duration(3723.0), "1 h 02 min 03 s");
    }

    /// Numbers that are not finite print as a dash, not "NaN".
    #[test]
    fn non_finite_numbers_print_as_a_dash() {
        assert_eq!(num(f64::NAN, 3).as_str(), "–");
        assert_eq!(signed(1.5, 2).as_str(), "<span class=\"num\">+1.50</span>");
        assert_eq!(opt(None, |v| num(v, 1)).as_str(), "–");
    }
}
