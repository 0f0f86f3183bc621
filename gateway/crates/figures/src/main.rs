//! `tuohy-figures`: draws a needle-insertion force curve as an SVG line chart.
//!
//! The input is the CSV written by the simulator, with exactly the header
//! `depth_mm,force_n,layer,stage`.  Force (N) is plotted against needle depth
//! (mm) in the style of figure 34 of the thesis: the curve is red while the
//! needle is still pressing on a layer (`pre`, before puncture) and green once
//! the layer has been punctured (`post`).  Every tissue layer is labelled once,
//! above the curve near the middle of its depth span.
//!
//! Optionally, `--reference-points FILE` adds published values as small black
//! circles with a label; that file has the header `depth_mm,force_n,label`.
//!
//! ```text
//! tuohy-figures --out FILE.svg --title "TEXT" [--reference-points FILE] INPUT.csv
//! ```

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, anyhow, bail};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// One-line usage summary printed on argument errors.
const USAGE: &str =
    "usage: tuohy-figures --out FILE.svg --title \"TEXT\" [--reference-points FILE] INPUT.csv";

/// Exact header expected on the force-curve CSV.
const CURVE_HEADER: &str = "depth_mm,force_n,layer,stage";

/// Exact header expected on the reference-points CSV.
const REFERENCE_HEADER: &str = "depth_mm,force_n,label";

/// Size of the produced SVG, in pixels.
const CANVAS: (u32, u32) = (1000, 600);

/// Colour of the curve before a layer is punctured.
const PRE_COLOUR: RGBColor = RGBColor(210, 30, 30);

/// Colour of the curve after a layer is punctured.
const POST_COLOUR: RGBColor = RGBColor(20, 150, 40);

/// Font family used for every piece of text (a generic family, so any SVG
/// renderer can resolve it).
const FONT: &str = "sans-serif";

/// Approximate size in pixels of the legend box, including its margin.
const LEGEND_SIZE: (i32, i32) = (170, 62);

/// Plotters font size of the layer labels (the SVG size is this / 1.24).
const LABEL_FONT_SIZE: f64 = 15.0;

/// Plotters font size of the reference-point labels.
const REFERENCE_FONT_SIZE: f64 = 14.0;

/// Where the needle is relative to the puncture of the current layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    /// The layer is being deformed but has not yet been punctured.
    Pre,
    /// The layer has been punctured; the needle is cutting through it.
    Post,
}

impl Stage {
    /// Parses the `stage` column (`pre` or `post`).
    fn parse(text: &str) -> Option<Self> {
        match text {
            "pre" => Some(Self::Pre),
            "post" => Some(Self::Post),
            _ => None,
        }
    }

    /// Line colour for this stage.
    fn colour(self) -> RGBColor {
        match self {
            Self::Pre => PRE_COLOUR,
            Self::Post => POST_COLOUR,
        }
    }

    /// Legend text for this stage.
    fn legend(self) -> &'static str {
        match self {
            Self::Pre => "before puncture",
            Self::Post => "after puncture",
        }
    }
}

/// One row of the force-curve CSV.
#[derive(Debug, Clone, PartialEq)]
struct Sample {
    /// Needle depth, mm.
    depth_mm: f64,
    /// Axial force on the needle, N.
    force_n: f64,
    /// Tissue layer the needle tip is in (snake_case name).
    layer: String,
    /// Whether that layer has been punctured yet.
    stage: Stage,
}

/// One row of the reference-points CSV.
#[derive(Debug, Clone, PartialEq)]
struct ReferencePoint {
    /// Depth of the point, mm.
    depth_mm: f64,
    /// Force of the point, N.
    force_n: f64,
    /// Text drawn next to the point.
    label: String,
}

/// A maximal run of consecutive samples sharing the same stage, drawn as one
/// series.  Except for the first run, `points[0]` is the last point of the
/// previous run, so that consecutive runs join without a gap.
#[derive(Debug, Clone, PartialEq)]
struct StageRun {
    /// Stage of every sample in the run.
    stage: Stage,
    /// `(depth_mm, force_n)` points of the run.
    points: Vec<(f64, f64)>,
}

/// The depth span over which the needle tip was in one layer.
#[derive(Debug, Clone, PartialEq)]
struct LayerSpan {
    /// Layer name as it appears in the CSV.
    layer: String,
    /// Depth of the first sample in the layer, mm.
    start_mm: f64,
    /// Depth of the last sample in the layer, mm.
    end_mm: f64,
}

/// Parsed command-line arguments.
#[derive(Debug)]
struct Args {
    /// SVG file to write.
    out: PathBuf,
    /// Caption drawn at the top of the chart.
    title: String,
    /// Optional CSV of reference points to mark.
    reference_points: Option<PathBuf>,
    /// Force-curve CSV to plot.
    input: PathBuf,
}

/// Outcome of parsing the command line.
enum Command {
    /// Draw a figure.
    Draw(Args),
    /// Print the usage line and exit successfully.
    Help,
}

/// An axis-aligned box in pixel coordinates, used to keep labels apart.
#[derive(Debug, Clone, Copy)]
struct PixelBox {
    /// Left edge.
    x0: i32,
    /// Top edge.
    y0: i32,
    /// Right edge.
    x1: i32,
    /// Bottom edge.
    y1: i32,
}

impl PixelBox {
    /// Whether two boxes overlap (touching edges do not count).
    fn overlaps(&self, other: &Self) -> bool {
        self.x0 < other.x1 && other.x0 < self.x1 && self.y0 < other.y1 && other.y0 < self.y1
    }
}

fn main() -> ExitCode {
    let command = match parse_args(std::env::args().skip(1)) {
        Ok(command) => command,
        Err(err) => {
            eprintln!("tuohy-figures: {err:#}");
            eprintln!("{USAGE}");
            return ExitCode::from(2);
        }
    };
    match command {
        Command::Help => {
            println!("{USAGE}");
            ExitCode::SUCCESS
        }
        Command::Draw(args) => match run(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(err) => {
                eprintln!("tuohy-figures: {err:#}");
                ExitCode::FAILURE
            }
        },
    }
}

/// Parses the arguments that follow the program name.
fn parse_args(args: impl IntoIterator<Item = String>) -> Result<Command> {
    let mut out = None;
    let mut title = None;
    let mut reference_points = None;
    let mut input = None;
    let mut args = args.into_iter();
    while let Some(arg) = args.next() {
        let mut value = |name: &str| {
            args.next()
                .ok_or_else(|| anyhow!("option {name} needs a value"))
        };
        match arg.as_str() {
            "-h" | "--help" => return Ok(Command::Help),
            "--out" => out = Some(PathBuf::from(value("--out")?)),
            "--title" => title = Some(value("--title")?),
            "--reference-points" => {
                reference_points = Some(PathBuf::from(value("--reference-points")?));
            }
            other if other.starts_with('-') && other != "-" => {
                bail!("unknown option {other}")
            }
            other => {
                if input.is_some() {
                    bail!("more than one input file given ({other})");
                }
                input = Some(PathBuf::from(other));
            }
        }
    }
    Ok(Command::Draw(Args {
        out: out.ok_or_else(|| anyhow!("missing --out FILE.svg"))?,
        title: title.ok_or_else(|| anyhow!("missing --title TEXT"))?,
        reference_points,
        input: input.ok_or_else(|| anyhow!("missing input CSV"))?,
    }))
}

/// Reads the inputs, draws the chart and writes the SVG.
fn run(args: &Args) -> Result<()> {
    let samples = parse_curve(&read_file(&args.input)?, &args.input.display().to_string())?;
    let references = match &args.reference_points {
        Some(path) => parse_references(&read_file(path)?, &path.display().to_string())?,
        None => Vec::new(),
    };
    let mut svg = String::new();
    draw_chart(&mut svg, &args.title, &samples, &references)?;
    std::fs::write(&args.out, svg).with_context(|| format!("cannot write {}", args.out.display()))
}

/// Reads a whole text file, naming it in the error.
fn read_file(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

/// Splits CSV text into numbered, trimmed, non-blank lines after checking
/// that the first line is exactly `header`.  `name` is used in messages.
fn data_lines<'a>(
    text: &'a str,
    name: &str,
    header: &str,
) -> Result<impl Iterator<Item = (usize, &'a str)>> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(index, line)| (index + 1, line.trim_end_matches('\r')));
    let first = lines
        .next()
        .map(|(_, line)| line.trim_start_matches('\u{feff}').trim())
        .unwrap_or_default();
    if first != header {
        bail!("{name}:1: expected header `{header}`, found `{first}`");
    }
    Ok(lines.filter(|(_, line)| !line.trim().is_empty()))
}

/// Parses a finite number from a CSV field.
fn parse_number(field: &str, column: &str, name: &str, line: usize) -> Result<f64> {
    let field = field.trim();
    match field.parse::<f64>() {
        Ok(value) if value.is_finite() => Ok(value),
        _ => bail!("{name}:{line}: {column} `{field}` is not a finite number"),
    }
}

/// Parses the force-curve CSV (`depth_mm,force_n,layer,stage`).
fn parse_curve(text: &str, name: &str) -> Result<Vec<Sample>> {
    let mut samples = Vec::new();
    for (line, row) in data_lines(text, name, CURVE_HEADER)? {
        let fields: Vec<&str> = row.split(',').map(str::trim).collect();
        let [depth, force, layer, stage] = fields.as_slice() else {
            bail!("{name}:{line}: expected 4 fields, found {}", fields.len());
        };
        if layer.is_empty() {
            bail!("{name}:{line}: empty layer name");
        }
        let stage = Stage::parse(stage)
            .ok_or_else(|| anyhow!("{name}:{line}: stage `{stage}` is neither `pre` nor `post`"))?;
        samples.push(Sample {
            depth_mm: parse_number(depth, "depth_mm", name, line)?,
            force_n: parse_number(force, "force_n", name, line)?,
            layer: (*layer).to_owned(),
            stage,
        });
    }
    if samples.is_empty() {
        bail!("{name}: no data rows after the header");
    }
    Ok(samples)
}

/// Parses the reference-points CSV (`depth_mm,force_n,label`).  The label is
/// everything after the second comma, with surrounding double quotes removed.
fn parse_references(text: &str, name: &str) -> Result<Vec<ReferencePoint>> {
    let mut points = Vec::new();
    for (line, row) in data_lines(text, name, REFERENCE_HEADER)? {
        let fields: Vec<&str> = row.splitn(3, ',').map(str::trim).collect();
        let [depth, force, label] = fields.as_slice() else {
            bail!("{name}:{line}: expected 3 fields, found {}", fields.len());
        };
        let label = label
            .strip_prefix('"')
            .and_then(|l| l.strip_suffix('"'))
            .unwrap_or(label);
        points.push(ReferencePoint {
            depth_mm: parse_number(depth, "depth_mm", name, line)?,
            force_n: parse_number(force, "force_n", name, line)?,
            label: label.to_owned(),
        });
    }
    if points.is_empty() {
        bail!("{name}: no data rows after the header");
    }
    Ok(points)
}

/// Splits the samples into maximal runs of the same stage.  Each run after
/// the first starts with the last point of the previous one, so the drawn
/// line is continuous while every segment keeps the colour of the stage it
/// leads into.
fn stage_runs(samples: &[Sample]) -> Vec<StageRun> {
    let mut runs: Vec<StageRun> = Vec::new();
    for sample in samples {
        let point = (sample.depth_mm, sample.force_n);
        match runs.last_mut() {
            Some(run) if run.stage == sample.stage => run.points.push(point),
            previous => {
                let mut points = Vec::new();
                if let Some(join) = previous.and_then(|run| run.points.last()) {
                    points.push(*join);
                }
                points.push(point);
                runs.push(StageRun {
                    stage: sample.stage,
                    points,
                });
            }
        }
    }
    runs
}

/// Groups consecutive samples by layer.  A layer that occurs in several
/// separate spans is reported once, for its widest span.
fn layer_spans(samples: &[Sample]) -> Vec<LayerSpan> {
    let mut spans: Vec<LayerSpan> = Vec::new();
    for sample in samples {
        match spans.last_mut() {
            Some(span) if span.layer == sample.layer => span.end_mm = sample.depth_mm,
            _ => spans.push(LayerSpan {
                layer: sample.layer.clone(),
                start_mm: sample.depth_mm,
                end_mm: sample.depth_mm,
            }),
        }
    }
    let width = |span: &LayerSpan| (span.end_mm - span.start_mm).abs();
    let mut unique: Vec<LayerSpan> = Vec::new();
    for span in spans {
        match unique.iter_mut().find(|kept| kept.layer == span.layer) {
            Some(kept) if width(&span) > width(kept) => *kept = span,
            Some(_) => {}
            None => unique.push(span),
        }
    }
    unique
}

/// Turns a snake_case layer name into display text.
fn display_name(layer: &str) -> String {
    layer.replace('_', " ")
}

/// Rough width in pixels of `text` drawn at plotters font size `size`
/// (sans-serif averages a little over half an em per character).
fn text_width(text: &str, size: f64) -> i32 {
    (text.chars().count() as f64 * size / 1.24 * 0.56).ceil() as i32
}

/// Rough height in pixels of one line of text at plotters font size `size`.
fn text_height(size: f64) -> i32 {
    (size / 1.24 * 1.05).ceil() as i32
}

/// Topmost pixel row (smallest y) of the polyline `curve`, given in pixel
/// coordinates, within the pixel columns `x0..=x1`, if it passes there.
fn curve_top(curve: &[(i32, i32)], x0: i32, x1: i32) -> Option<i32> {
    let mut top: Option<i32> = None;
    let mut consider = |y: i32| top = Some(top.map_or(y, |t| t.min(y)));
    for pair in curve.windows(2) {
        let [(ax, ay), (bx, by)] = [pair[0], pair[1]];
        let (lo, hi) = (ax.min(bx), ax.max(bx));
        if hi < x0 || lo > x1 {
            continue;
        }
        let at = |x: i32| {
            if ax == bx {
                ay.min(by)
            } else {
                let t = f64::from(x - ax) / f64::from(bx - ax);
                (f64::from(ay) + t * f64::from(by - ay)).round() as i32
            }
        };
        for x in [ax, bx, x0, x1] {
            if (lo..=hi).contains(&x) && (x0..=x1).contains(&x) {
                consider(at(x));
            }
        }
    }
    top
}

/// Draws the whole chart into `svg`.
fn draw_chart(
    svg: &mut String,
    title: &str,
    samples: &[Sample],
    references: &[ReferencePoint],
) -> Result<()> {
    let root = SVGBackend::with_string(svg, CANVAS).into_drawing_area();
    root.fill(&WHITE).map_err(plot_error)?;
    let plot_area = root
        .titled(title, (FONT, 24).into_font())
        .map_err(plot_error)?;

    let depths = samples
        .iter()
        .map(|s| s.depth_mm)
        .chain(references.iter().map(|r| r.depth_mm));
    let (min_depth, max_depth) = depths.fold((0.0_f64, f64::NEG_INFINITY), |(lo, hi), d| {
        (lo.min(d), hi.max(d))
    });
    let max_depth = if max_depth > min_depth {
        max_depth
    } else {
        min_depth + 1.0
    };
    let max_force = samples
        .iter()
        .map(|s| s.force_n)
        .chain(references.iter().map(|r| r.force_n))
        .fold(0.0_f64, f64::max);
    let y_top = if max_force > 0.0 {
        max_force * 1.1
    } else {
        1.0
    };
    // The axis starts at 0 N; only a (physically odd) negative force extends it.
    let min_force = samples.iter().map(|s| s.force_n).fold(0.0_f64, f64::min);
    let y_bottom = min_force * 1.1;

    let mut chart = ChartBuilder::on(&plot_area)
        .margin_top(10)
        .margin_left(10)
        .margin_right(30)
        .margin_bottom(10)
        .x_label_area_size(50)
        .y_label_area_size(60)
        .build_cartesian_2d(min_depth..max_depth, y_bottom..y_top)
        .map_err(plot_error)?;

    chart
        .configure_mesh()
        .x_desc("Needle depth (mm)")
        .y_desc("Force (N)")
        .axis_desc_style((FONT, 18))
        .label_style((FONT, 15))
        .bold_line_style(RGBColor(218, 218, 218))
        .light_line_style(RGBColor(245, 245, 245))
        .draw()
        .map_err(plot_error)?;

    let runs = stage_runs(samples);
    let mut legend_done = [false, false];
    for run in &runs {
        let colour = run.stage.colour();
        let series = chart
            .draw_series(LineSeries::new(
                run.points.iter().copied(),
                colour.stroke_width(2),
            ))
            .map_err(plot_error)?;
        let slot = usize::from(run.stage == Stage::Post);
        if !legend_done[slot] {
            legend_done[slot] = true;
            series.label(run.stage.legend()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
        }
    }

    // Pixel-space geometry for label placement.
    let curve: Vec<(i32, i32)> = samples
        .iter()
        .map(|s| chart.backend_coord(&(s.depth_mm, s.force_n)))
        .collect();
    let (plot_x, plot_y) = chart.plotting_area().get_pixel_range();

    // Put the legend in whichever upper corner the curve leaves emptier, and
    // keep labels out of (roughly) the box it will occupy.
    let width_px = plot_x.end - plot_x.start;
    let left = curve_top(&curve, plot_x.start, plot_x.start + width_px / 4);
    let right = curve_top(&curve, plot_x.end - width_px / 4, plot_x.end);
    let (position, legend_x0) = if right.unwrap_or(plot_y.end) > left.unwrap_or(plot_y.end) {
        (SeriesLabelPosition::UpperRight, plot_x.end - LEGEND_SIZE.0)
    } else {
        (SeriesLabelPosition::UpperLeft, plot_x.start)
    };
    let mut occupied = vec![PixelBox {
        x0: legend_x0,
        y0: plot_y.start,
        x1: legend_x0 + LEGEND_SIZE.0,
        y1: plot_y.start + LEGEND_SIZE.1,
    }];

    // Reference points: small black circles, label to the upper right.
    let ref_style = TextStyle::from((FONT, REFERENCE_FONT_SIZE).into_font()).color(&BLACK);
    for point in references {
        let (px, py) = chart.backend_coord(&(point.depth_mm, point.force_n));
        root.draw(&Circle::new((px, py), 4, BLACK.filled()))
            .map_err(plot_error)?;
        let width = text_width(&point.label, REFERENCE_FONT_SIZE);
        let height = text_height(REFERENCE_FONT_SIZE);
        // Flip to the left of the point if the label would leave the plot.
        let (anchor, tx, x0) = if px + 6 + width > plot_x.end {
            (HPos::Right, px - 6, px - 6 - width)
        } else {
            (HPos::Left, px + 6, px + 6)
        };
        let ty = py - 4;
        root.draw_text(
            &point.label,
            &ref_style.pos(Pos::new(anchor, VPos::Bottom)),
            (tx, ty),
        )
        .map_err(plot_error)?;
        occupied.push(PixelBox {
            x0,
            y0: ty - height,
            x1: x0 + width,
            y1: ty,
        });
        occupied.push(PixelBox {
            x0: px - 5,
            y0: py - 5,
            x1: px + 5,
            y1: py + 5,
        });
    }

    // Layer labels: above the curve, lifted in steps until they clear the
    // labels already placed.
    let label_style = TextStyle::from((FONT, LABEL_FONT_SIZE).into_font())
        .color(&RGBColor(40, 40, 40))
        .pos(Pos::new(HPos::Center, VPos::Bottom));
    let leader_style = RGBColor(150, 150, 150).stroke_width(1);
    let height = text_height(LABEL_FONT_SIZE);
    let gap = 8;
    let step = height + 3;
    let mut spans = layer_spans(samples);
    spans.sort_by(|a, b| a.start_mm.total_cmp(&b.start_mm));
    for span in &spans {
        let text = display_name(&span.layer);
        let width = text_width(&text, LABEL_FONT_SIZE);
        let mid = (span.start_mm + span.end_mm) / 2.0;
        let (mx, _) = chart.backend_coord(&(mid, 0.0));
        let half = width / 2 + 2;
        let cx = mx.clamp(
            plot_x.start + half,
            (plot_x.end - half).max(plot_x.start + half),
        );
        let (x0, x1) = (cx - half, cx + half);
        let base = curve_top(&curve, x0, x1).unwrap_or(plot_y.end) - gap;
        let mut chosen = None;
        for level in 0..12 {
            let bottom = base - level * step;
            let candidate = PixelBox {
                x0,
                y0: bottom - height,
                x1,
                y1: bottom,
            };
            // Allow labels to spill a little into the margin under the title.
            if candidate.y0 < plot_y.start - 10 {
                break;
            }
            if !occupied.iter().any(|b| b.overlaps(&candidate)) {
                chosen = Some((level, candidate));
                break;
            }
        }
        let (level, placed) = chosen.unwrap_or((
            0,
            PixelBox {
                x0,
                y0: base - height,
                x1,
                y1: base,
            },
        ));
        if level > 0 {
            let curve_y = curve_top(&curve, mx, mx).unwrap_or(plot_y.end);
            root.draw(&PathElement::new(
                vec![(mx, placed.y1 + 1), (mx, curve_y - 3)],
                leader_style,
            ))
            .map_err(plot_error)?;
        }
        root.draw_text(&text, &label_style, (cx, placed.y1))
            .map_err(plot_error)?;
        occupied.push(placed);
    }

    chart
        .configure_series_labels()
        .position(position)
        .label_font((FONT, 16))
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(180, 180, 180))
        .draw()
        .map_err(plot_error)?;

    root.present().map_err(plot_error)?;
    Ok(())
}

/// Converts a plotters drawing error into an `anyhow` error.
fn plot_error<E: std::error::Error + Send + Sync>(err: DrawingAreaErrorKind<E>) -> anyhow::Error {
    anyhow!("drawing failed: {err}")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small curve: skin punctured, then fat, then the ligamentum flavum.
    const CURVE: &str = "depth_mm,force_n,layer,stage\n\
        0.0,0.0,skin,pre\n\
        1.0,1.5,skin,pre\n\
        1.5,0.8,skin,post\n\
        3.0,0.9,fat,post\n\
        4.0,1.2,ligamentum_flavum,pre\n\
        5.0,3.0,ligamentum_flavum,pre\n\
        5.5,0.4,ligamentum_flavum,post\n";

    #[test]
    fn parses_valid_curve() -> Result<()> {
        let samples = parse_curve(CURVE, "t.csv")?;
        assert_eq!(samples.len(), 7);
        assert_eq!(samples[4].layer, "ligamentum_flavum");
        assert_eq!(samples[2].stage, Stage::Post);
        assert!((samples[5].force_n - 3.0).abs() < 1e-12);
        Ok(())
    }

    #[test]
    fn rejects_bad_header() {
        let err = parse_curve("depth,force,layer,stage\n1,2,skin,pre\n", "t.csv")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.starts_with("t.csv:1: expected header"), "{err}");
    }

    #[test]
    fn reports_line_of_bad_number_and_empty_data() {
        let text = "depth_mm,force_n,layer,stage\n1,2,skin,pre\n\n2,abc,skin,pre\n";
        let err = parse_curve(text, "t.csv")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.starts_with("t.csv:4: force_n `abc`"), "{err}");
        assert!(parse_curve("depth_mm,force_n,layer,stage\r\n\r\n", "t.csv").is_err());
        assert!(parse_curve("depth_mm,force_n,layer,stage\n1,2,skin,during\n", "t").is_err());
    }

    #[test]
    fn splits_stage_runs_and_joins_them() -> Result<()> {
        let runs = stage_runs(&parse_curve(CURVE, "t.csv")?);
        let stages: Vec<Stage> = runs.iter().map(|r| r.stage).collect();
        assert_eq!(stages, [Stage::Pre, Stage::Post, Stage::Pre, Stage::Post]);
        assert_eq!(runs[0].points, [(0.0, 0.0), (1.0, 1.5)]);
        // Each later run starts where the previous one ended.
        assert_eq!(runs[1].points, [(1.0, 1.5), (1.5, 0.8), (3.0, 0.9)]);
        assert_eq!(runs[2].points[0], (3.0, 0.9));
        assert_eq!(runs[3].points, [(5.0, 3.0), (5.5, 0.4)]);
        Ok(())
    }

    #[test]
    fn groups_layer_spans() -> Result<()> {
        let spans = layer_spans(&parse_curve(CURVE, "t.csv")?);
        let names: Vec<&str> = spans.iter().map(|s| s.layer.as_str()).collect();
        assert_eq!(names, ["skin", "fat", "ligamentum_flavum"]);
        assert!((spans[2].start_mm - 4.0).abs() < 1e-12);
        assert!((spans[2].end_mm - 5.5).abs() < 1e-12);
        assert_eq!(display_name("ligamentum_flavum"), "ligamentum flavum");
        Ok(())
    }

    #[test]
    fn parses_reference_points_with_quoted_label() -> Result<()> {
        let text = "depth_mm,force_n,label\n13.9,6.0,\"LF peak, thesis\"\n";
        let points = parse_references(text, "r.csv")?;
        assert_eq!(points[0].label, "LF peak, thesis");
        assert!((points[0].depth_mm - 13.9).abs() < 1e-12);
        Ok(())
    }

    #[test]
    fn parses_arguments() -> Result<()> {
        let args = ["--out", "a.svg", "--title", "T", "in.csv"].map(String::from);
        let Command::Draw(args) = parse_args(args)? else {
            bail!("expected a draw command");
        };
        assert_eq!(args.out, PathBuf::from("a.svg"));
        assert_eq!(args.input, PathBuf::from("in.csv"));
        assert!(args.reference_points.is_none());
        assert!(parse_args(["--out".to_owned()]).is_err());
        Ok(())
    }
}
