//! `ctcr inspect FILE.mcap`: what a ROS 2 bag holds, to choose the topics
//! and the joint name for `ctcr calibrate --mcap`.

use std::path::PathBuf;

use serde_json::json;

use crate::failure::is_stdout;
use crate::Failure;

#[derive(clap::Args)]
pub struct Args {
    /// The bag (MCAP file, e.g. from `ros2 bag record -s mcap`).
    file: PathBuf,
    /// Also write the listing as JSON here (`-`: standard output).
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<(), Failure> {
    let bag = ctcr_bag::Bag::open(&a.file).map_err(Failure::input)?;
    let topics = bag.topics().map_err(Failure::input)?;
    let to_stderr = a.json.as_deref().is_some_and(is_stdout);
    let say = |line: String| crate::summary_line(to_stderr, &line);
    let messages: usize = topics.iter().map(|t| t.count).sum();
    let span = topics
        .iter()
        .filter_map(|t| t.span_s)
        .reduce(|(a, b), (c, d)| (a.min(c), b.max(d)));
    say(format!(
        "{}: {} topics, {messages} messages{}",
        a.file.display(),
        topics.len(),
        span.map(|(s, e)| format!(", {:.3} s of log time ({s:.6} .. {e:.6} s)", e - s))
            .unwrap_or_default()
    ));
    // Each column as wide as its widest entry, and at least its heading.
    let column_width = |heading: &str, of: fn(&ctcr_bag::TopicInfo) -> &str| {
        topics
            .iter()
            .map(|t| of(t).len())
            .fold(heading.len(), usize::max)
    };
    let width = column_width("topic", |t| &t.topic);
    let type_width = column_width("type", |t| &t.message_type);
    say(format!(
        "{:<width$}  {:<type_width$}  {:>8}  {:>10}  {:>10}",
        "topic", "type", "messages", "span (s)", "rate (Hz)"
    ));
    for t in &topics {
        let (duration, rate) = match (t.span_s, t.mean_rate_hz()) {
            (Some((s, e)), r) => (
                format!("{:.3}", e - s),
                r.map_or("-".into(), |r| format!("{r:.2}")),
            ),
            (None, _) => ("-".into(), "-".into()),
        };
        let encoding = if t.message_encoding == "cdr" {
            String::new()
        } else {
            format!("  (encoding {}: not readable by ctcr)", t.message_encoding)
        };
        say(format!(
            "{:<width$}  {:<type_width$}  {:>8}  {duration:>10}  {rate:>10}{encoding}",
            t.topic, t.message_type, t.count
        ));
        if !t.joint_names.is_empty() {
            say(format!(
                "{:<width$}  joints: {}",
                "",
                t.joint_names.join(", ")
            ));
        }
    }
    if let Some(path) = &a.json {
        let list: Vec<_> = topics
            .iter()
            .map(|t| {
                json!({
                    "topic": t.topic,
                    "message_type": t.message_type,
                    "message_encoding": t.message_encoding,
                    "messages": t.count,
                    "start_s": t.span_s.map(|s| s.0),
                    "end_s": t.span_s.map(|s| s.1),
                    "mean_rate_hz": t.mean_rate_hz(),
                    "joint_names": t.joint_names,
                })
            })
            .collect();
        crate::calibrate::write_json(path, &json!({ "file": a.file, "topics": list }))?;
    }
    Ok(())
}
