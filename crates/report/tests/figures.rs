//! Every figure rendered to a temporary SVG and read back as text: edge
//! cases (one tube, one series, one configuration, a one-sample pass, long
//! labels) render; empty input is a typed error; log ticks read as round
//! numbers that fit their label area; the 5 % line is dashed as its legend
//! says; legends sit in their own band above the data.

use std::path::{Path, PathBuf};

use ctcr_calib::stats::{PValues, SeriesStats};
use ctcr_calib::{calibrate, Calibration, SensorKind, Settings, TimeSeries};
use ctcr_report::{
    calibration_figure, pvalue_figure, reproducibility_figure, sensitivity_figure, PlotError,
};
use ctcr_sim::{simulate, CircleTip, RecordingConfig};

/// An SVG `<text>`: position, font size, anchor and content.
#[derive(Debug)]
struct SvgText {
    x: f64,
    y: f64,
    size: f64,
    anchor: String,
    text: String,
}

/// An SVG `<circle>`.
#[derive(Debug)]
struct SvgCircle {
    cx: f64,
    cy: f64,
    r: f64,
}

fn attr(tag: &str, name: &str) -> Option<String> {
    let key = format!(" {name}=\"");
    let start = tag.find(&key)? + key.len();
    let end = tag[start..].find('"')? + start;
    Some(tag[start..end].to_string())
}

fn num(tag: &str, name: &str) -> f64 {
    attr(tag, name)
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no numeric {name} in {tag}"))
}

/// Opening tags named `name`, with what follows each up to the next tag.
fn elements<'a>(svg: &'a str, name: &str) -> Vec<(&'a str, &'a str)> {
    let open = format!("<{name} ");
    svg.match_indices(&open)
        .map(|(i, _)| {
            let end = svg[i..].find('>').unwrap() + i + 1;
            let body_end = svg[end..].find('<').map_or(svg.len(), |j| end + j);
            (&svg[i..end], &svg[end..body_end])
        })
        .collect()
}

/// Each `name` element turned into a value by `make(tag, text)`.
fn parse<T>(svg: &str, name: &str, make: impl Fn(&str, &str) -> T) -> Vec<T> {
    elements(svg, name)
        .into_iter()
        .map(|(tag, body)| make(tag, body))
        .collect()
}

fn texts(svg: &str) -> Vec<SvgText> {
    parse(svg, "text", |tag, body| SvgText {
        x: num(tag, "x"),
        y: num(tag, "y"),
        size: num(tag, "font-size"),
        anchor: attr(tag, "text-anchor").unwrap_or_default(),
        text: body.trim().to_string(),
    })
}

fn circles(svg: &str) -> Vec<SvgCircle> {
    parse(svg, "circle", |tag, _| SvgCircle {
        cx: num(tag, "cx"),
        cy: num(tag, "cy"),
        r: num(tag, "r"),
    })
}

/// Two-point polylines: ((x0, y0), (x1, y1)).
fn segments(svg: &str) -> Vec<((f64, f64), (f64, f64))> {
    elements(svg, "polyline")
        .into_iter()
        .filter_map(|(tag, _)| {
            let pts: Vec<(f64, f64)> = attr(tag, "points")?
                .split_whitespace()
                .map(|p| {
                    let (x, y) = p.split_once(',').unwrap();
                    (x.parse().unwrap(), y.parse().unwrap())
                })
                .collect();
            (pts.len() == 2).then(|| (pts[0], pts[1]))
        })
        .collect()
}

fn svg_width(svg: &str) -> f64 {
    num(&svg[..svg.find('>').unwrap()], "width")
}

/// Estimated advance of SVG text: sans-serif averages ~0.6 em a character.
fn text_width(t: &SvgText) -> f64 {
    0.6 * t.size * t.text.chars().count() as f64
}

/// The legend band's bottom: the lowest legend label's baseline box.
fn legend_bottom(all: &[SvgText], labels: &[&str]) -> f64 {
    let mut bottom: f64 = 0.0;
    for l in labels {
        let t = all
            .iter()
            .find(|t| t.text == *l)
            .unwrap_or_else(|| panic!("legend label {l:?} missing"));
        bottom = bottom.max(t.y + t.size);
    }
    bottom
}

struct Out {
    _dir: tempfile::TempDir,
    path: PathBuf,
}

fn out(name: &str) -> Out {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    Out { _dir: dir, path }
}

fn read(path: &Path) -> String {
    let svg = std::fs::read_to_string(path).unwrap();
    assert!(
        !svg.contains("NaN") && !svg.contains("inf"),
        "non-finite value drawn"
    );
    svg
}

fn stat(series: &str, tube: usize, sigma: f64) -> SeriesStats {
    SeriesStats {
        series: series.into(),
        tube,
        n: 10,
        mean_deg: 0.0,
        sigma_deg: sigma,
        ci_low_deg: 0.7 * sigma,
        ci_high_deg: 1.8 * sigma,
    }
}

fn pvalues(tube: usize, series: &[&str], p_off: f64) -> PValues {
    let n = series.len();
    PValues {
        tube,
        series: series.iter().map(|s| s.to_string()).collect(),
        p: (0..n)
            .map(|a| (0..n).map(|b| if a == b { 1.0 } else { p_off }).collect())
            .collect(),
    }
}

/// Tick labels of the y axis: right-aligned texts that parse as numbers.
fn y_ticks(all: &[SvgText]) -> Vec<&SvgText> {
    all.iter()
        .filter(|t| t.anchor == "end" && t.text.parse::<f64>().is_ok())
        .collect()
}

/// Fig. 9's log ticks read as round numbers (not 9.999999999999999e-6) and
/// fit inside the figure (a right-aligned label must not start left of 0).
#[test]
fn pvalue_ticks_read_as_round_numbers_and_are_not_clipped() {
    let o = out("p.svg");
    let ps = vec![
        pvalues(1, &["inductive", "hall"], 2e-5),
        pvalues(2, &["inductive", "hall"], 0.4),
    ];
    pvalue_figure(&ps, &o.path).unwrap();
    let all = texts(&read(&o.path));
    let ticks = y_ticks(&all);
    let labels: Vec<&str> = ticks.iter().map(|t| t.text.as_str()).collect();
    for want in ["1e-5", "1e-4", "0.001", "0.01", "0.1", "1"] {
        assert!(labels.contains(&want), "tick {want} missing in {labels:?}");
    }
    for t in &ticks {
        assert!(
            t.text.len() <= 6,
            "tick label {:?} is not a round number",
            t.text
        );
        assert!(
            t.x - text_width(t) >= 0.0,
            "tick label {:?} is clipped",
            t.text
        );
    }
}

/// Fig. 8's σ axis is a log axis too: the same round tick labels.
#[test]
fn sigma_ticks_read_as_round_numbers() {
    let o = out("sigma.svg");
    let stats = vec![stat("inductive", 1, 0.002), stat("hall", 1, 0.3)];
    reproducibility_figure(&stats, &o.path).unwrap();
    let all = texts(&read(&o.path));
    let ticks = y_ticks(&all);
    assert!(ticks.len() >= 3, "{ticks:?}");
    for t in &ticks {
        assert!(t.text.len() <= 6, "tick label {:?}", t.text);
        assert!(
            !t.text.contains("9999") && !t.text.contains("0000"),
            "{:?}",
            t.text
        );
    }
}

/// The caption and the legend say the 5 % line is dashed: it is drawn as
/// many short collinear segments with gaps, at the height of p = 0.05
/// between the 0.01 and 0.1 ticks, and no solid line runs there.
#[test]
fn pvalue_five_percent_line_is_dashed_as_its_legend_says() {
    let o = out("p.svg");
    pvalue_figure(&[pvalues(1, &["a", "b", "c"], 0.2)], &o.path).unwrap();
    let svg = read(&o.path);
    let all = texts(&svg);
    assert!(all.iter().any(|t| t.text == "p = 0.05"), "legend entry");
    let tick_y = |l: &str| {
        all.iter()
            .find(|t| t.anchor == "end" && t.text == l)
            .unwrap()
            .y
    };
    let (y01, y1) = (tick_y("0.01"), tick_y("0.1"));
    let y05 = y01 + (y1 - y01) * 5f64.log10();
    let band = legend_bottom(&all, &["p = 0.05"]);
    let mut dashes: Vec<(f64, f64)> = segments(&svg)
        .into_iter()
        .filter(|(a, b)| a.1 == b.1 && a.1 > band && (a.1 - y05).abs() <= 3.0)
        .map(|(a, b)| (a.0.min(b.0), a.0.max(b.0)))
        .collect();
    dashes.sort_by(|a, b| a.0.total_cmp(&b.0));
    assert!(
        dashes.len() >= 20,
        "{} dashes at y = {y05:.1}",
        dashes.len()
    );
    for w in dashes.windows(2) {
        assert!(w[1].0 > w[0].1, "dashes {:?} and {:?} touch", w[0], w[1]);
    }
    assert!(dashes.iter().all(|d| d.1 - d.0 <= 10.0), "a solid stretch");
}

/// Legends stand in a band between the caption and the plot: every data
/// point lies below it, even points at the top of the range (σ maximum,
/// p = 1), where a legend inside the plot would cover them.
#[test]
fn legends_do_not_cover_data() {
    let o = out("sigma.svg");
    let stats = vec![
        stat("inductive", 1, 1.0),
        stat("hall", 1, 0.01),
        stat("em", 2, 0.9),
    ];
    reproducibility_figure(&stats, &o.path).unwrap();
    assert_data_below_legend(&o.path, &["inductive", "hall", "em"], 3);

    let o = out("p.svg");
    let mut near_one = pvalues(1, &["inductive", "hall", "em"], 1.0);
    near_one.p[0][2] = 0.97;
    pvalue_figure(&[near_one], &o.path).unwrap();
    assert_data_below_legend(&o.path, &["inductive-hall", "inductive-em", "hall-em"], 3);
}

/// The figure at `path` has `points` data dots (radius 5), all below the
/// legend band that holds `labels`.
fn assert_data_below_legend(path: &Path, labels: &[&str], points: usize) {
    let svg = read(path);
    let band = legend_bottom(&texts(&svg), labels);
    let data: Vec<SvgCircle> = circles(&svg).into_iter().filter(|c| c.r == 5.0).collect();
    assert_eq!(data.len(), points);
    assert!(
        data.iter().all(|c| c.cy - c.r > band),
        "{data:?} vs band {band}"
    );
}

/// Long series names appear in full in the legend, inside the figure;
/// names too long for any legend are cut with an ellipsis, not run off.
#[test]
fn long_labels_are_drawn_in_full_or_cut_visibly() {
    let long = "inductive-sensor-from-above-round-12-with-a-long-suffix";
    let o = out("sigma.svg");
    let stats = vec![
        stat(long, 1, 0.01),
        stat("hall", 1, 0.02),
        stat(long, 2, 0.03),
    ];
    reproducibility_figure(&stats, &o.path).unwrap();
    let svg = read(&o.path);
    let all = texts(&svg);
    let t = all
        .iter()
        .find(|t| t.text == long)
        .expect("full long label");
    assert!(
        t.x + text_width(t) <= svg_width(&svg),
        "label runs off the figure"
    );

    let very_long = "x".repeat(300);
    let o = out("p.svg");
    pvalue_figure(&[pvalues(1, &[&very_long, "hall"], 0.3)], &o.path).unwrap();
    let svg = read(&o.path);
    let all = texts(&svg);
    let cut = all
        .iter()
        .find(|t| t.text.ends_with('…'))
        .expect("cut label");
    assert!(cut.text.starts_with("xxxx"));
    assert!(
        cut.x + text_width(cut) <= svg_width(&svg),
        "cut label runs off"
    );
}

/// One tube with one series renders, and the tube axis is labelled with the
/// tube's number (3), not its position on the axis.
#[test]
fn a_single_tube_and_series_render_with_the_tube_number() {
    let o = out("sigma.svg");
    reproducibility_figure(&[stat("inductive", 3, 0.05)], &o.path).unwrap();
    let svg = read(&o.path);
    let all = texts(&svg);
    let x_labels: Vec<&str> = all
        .iter()
        .filter(|t| t.anchor == "middle" && t.text.parse::<u32>().is_ok())
        .map(|t| t.text.as_str())
        .collect();
    assert_eq!(x_labels, ["3"]);
    assert_eq!(circles(&svg).iter().filter(|c| c.r == 5.0).count(), 1);
}

/// Nothing to plot is a typed error, and no file is written.
#[test]
fn empty_inputs_are_refused_with_a_typed_error() {
    let o = out("x.svg");
    let empty = |r: Result<(), PlotError>| {
        assert!(matches!(r, Err(PlotError::Empty { .. })), "{r:?}");
        assert!(!o.path.exists());
    };
    empty(reproducibility_figure(&[], &o.path));
    empty(pvalue_figure(&[], &o.path));
    // One series per tube: no pair to compare.
    empty(pvalue_figure(&[pvalues(1, &["inductive"], 1.0)], &o.path));
    let names = vec!["dalpha1".to_string()];
    empty(sensitivity_figure(
        &[],
        &[("position", vec![vec![0.5]])],
        &[[0.0; 3]],
        &o.path,
    ));
    empty(sensitivity_figure(&names, &[], &[[0.0; 3]], &o.path));
    empty(sensitivity_figure(
        &names,
        &[("position", vec![])],
        &[[0.0; 3]],
        &o.path,
    ));
    empty(sensitivity_figure(
        &names,
        &[("position", vec![vec![0.5]])],
        &[],
        &o.path,
    ));
    let e = sensitivity_figure(
        &names,
        &[("position", vec![vec![0.5, 0.2]])],
        &[[0.0; 3]],
        &o.path,
    );
    assert!(matches!(e, Err(PlotError::Mismatch { .. })), "{e:?}");
    let mut short = pvalues(1, &["a", "b"], 0.5);
    short.p.truncate(1);
    let e = pvalue_figure(&[short], &o.path);
    assert!(matches!(e, Err(PlotError::Mismatch { .. })), "{e:?}");
    let msg = reproducibility_figure(&[], &o.path)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("x.svg") && msg.contains("empty") && !msg.contains('\n'),
        "{msg}"
    );
}

/// Fig. 3 with one configuration and long parameter names: bars, legend and
/// the tip panels render; configuration ticks are whole numbers only.
#[test]
fn sensitivity_figure_renders_one_configuration_with_long_names() {
    let o = out("fig3.svg");
    let names: Vec<String> = (1..=6)
        .map(|k| format!("home offset of tube {k} (long name)"))
        .collect();
    let row = vec![0.9, 0.05, 0.02, 0.4, 0.3, 1.2];
    let panels = [("position", vec![row.clone()]), ("orientation", vec![row])];
    sensitivity_figure(&names, &panels, &[[10.0, -20.0, 150.0]], &o.path).unwrap();
    let svg = read(&o.path);
    let all = texts(&svg);
    for n in &names {
        assert!(
            all.iter().filter(|t| t.text == *n).count() == 2,
            "legend {n}"
        );
    }
    assert!(all
        .iter()
        .any(|t| t.text == "Total effects S_T: orientation"));
    let config_ticks: Vec<&str> = all
        .iter()
        .filter(|t| t.anchor == "middle" && t.y < 840.0 && t.text.parse::<f64>().is_ok())
        .map(|t| t.text.as_str())
        .collect();
    assert_eq!(config_ticks, ["1", "1"], "one configuration per panel");
}

fn simulated_calibration() -> (Calibration, Settings) {
    let cfg = RecordingConfig::for_sensor(SensorKind::Inductive, 3);
    let mut tip = CircleTip {
        radius_m: cfg.radius_mm * 1e-3,
        center_m: [0.0; 3],
    };
    let rec = simulate(&cfg, &mut tip).unwrap();
    let joint = TimeSeries {
        time_s: rec.joint.iter().map(|r| r.0).collect(),
        value: rec.joint.iter().map(|r| r.1).collect(),
    };
    let signal = TimeSeries {
        time_s: rec.signal.iter().map(|r| r.0).collect(),
        value: rec.signal.iter().map(|r| r.1[0]).collect(),
    };
    let settings = Settings::new(SensorKind::Inductive);
    (calibrate(&joint, &signal, &settings).unwrap(), settings)
}

/// Fig. 5 from a simulated inductive recording: three panels, the
/// segmentation legend above the data, no non-finite values; a pass cut to
/// a single sample still renders; an empty pass is refused.
#[test]
fn calibration_figure_renders_and_handles_a_one_sample_pass() {
    let (mut cal, settings) = simulated_calibration();
    let o = out("fig5.svg");
    calibration_figure(&cal, &settings, &o.path).unwrap();
    let svg = read(&o.path);
    let all = texts(&svg);
    assert!(all
        .iter()
        .any(|t| t.text == "S-9 segmentation (normalised)"));
    assert!(all.iter().any(|t| t.text.starts_with("S-10 pass 1")));
    assert!(all.iter().any(|t| t.text.starts_with("S-10 pass 2")));
    let band = legend_bottom(&all, &["data", "f_cp", "t_C"]);
    let samples: Vec<SvgCircle> = circles(&svg)
        .into_iter()
        .filter(|c| c.r == 1.0 && c.cx < 500.0)
        .collect();
    assert_eq!(samples.len(), cal.synced.time_s.len());
    assert!(
        samples.iter().all(|c| c.cy - c.r > band),
        "legend covers samples"
    );

    let pass = &mut cal.passes[1];
    pass.alpha_deg.truncate(1);
    pass.value.truncate(1);
    let o = out("fig5-one.svg");
    calibration_figure(&cal, &settings, &o.path).unwrap();
    read(&o.path);

    cal.passes[1].alpha_deg.clear();
    cal.passes[1].value.clear();
    let o = out("fig5-empty.svg");
    let e = calibration_figure(&cal, &settings, &o.path);
    assert!(matches!(e, Err(PlotError::Empty { .. })), "{e:?}");
    assert!(!o.path.exists());
}
