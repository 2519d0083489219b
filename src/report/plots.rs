//! Line plots of a run (plotters), each as PNG and SVG: the Grood–Suntay kinematics, the
//! ligament forces, the contact forces and the calibration. Text is set in DejaVu Sans, built
//! into the binary (`assets/fonts`, its licence beside it), so no system font is needed.

use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::FontStyle;

use super::baseline_text::BaselineText;

/// One curve.
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    /// Drawn thick and in colour; the others thin and grey.
    pub highlight: bool,
    /// A dot at each point, not joined: samples, such as a measured trial that flexes and
    /// extends, which a line in flexion order would zigzag through.
    pub dots: bool,
}

/// One panel: axes with their units, and its curves.
pub struct Plot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// A millimetre across is a millimetre up: for shapes, such as a section and its fitted
    /// ellipse, rather than curves.
    pub equal_axes: bool,
}

/// A picture in both formats.
pub struct Picture {
    pub png: Vec<u8>,
    pub svg: String,
}

pub(crate) static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

pub(crate) fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The font is a fixed, valid file: failing here is a build defect.
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
            .map_err(|_| ())
            .expect("the built-in font loads");
    });
}

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];

/// The line of each round of [`COLOURS`] (dash and gap, pixels; `None` solid): a panel of
/// more series than colours (twelve meniscal horns and coronaries) would otherwise give two
/// fibres one legend mark.
const DASHES: [Option<(i32, i32)>; 3] = [None, Some((7, 4)), Some((2, 3))];

fn range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
            (l.min(v), h.max(v))
        });
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    // A constant series (the same increment at every angle) gets a range of its own size,
    // not one of a few thousandths whose ticks read 0.4992, 0.4994, …
    let span = if hi - lo > 1e-12 { hi - lo } else { hi.abs() };
    let pad = (span * 0.05).max(1e-3);
    (lo - pad)..(hi + pad)
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    plots: &[Plot],
    columns: usize,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let rows = plots.len().div_ceil(columns);
    let areas = root.split_evenly((rows, columns));
    for (plot, area) in plots.iter().zip(areas) {
        let xs = range(
            plot.series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.0)),
        );
        let ys = range(
            plot.series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.1)),
        );
        let names = legend_names(plot);
        let (area, beside) = match legend_column_px(&area, plot, &names, xs.clone(), ys.clone()) {
            Some(column) => {
                let (chart_area, column_area) =
                    area.split_horizontally(area.dim_in_pixel().0 as i32 - column);
                (chart_area, Some(column_area))
            }
            None => (area, None),
        };
        let (xs, ys) = match plot.equal_axes {
            true => to_scale(&area, &plot.title, xs, ys),
            false => (xs, ys),
        };
        let mut chart = axes(&area, [&plot.title, &plot.x_label, &plot.y_label], xs, ys)?;
        let mut colour = 0;
        let mut marks = vec![];
        for s in &plot.series {
            let mark = if s.highlight {
                let c = COLOURS[colour % COLOURS.len()];
                let dash = DASHES[(colour / COLOURS.len()) % DASHES.len()];
                colour += 1;
                Mark {
                    style: c.stroke_width(2),
                    dash,
                    dots: s.dots,
                }
            } else {
                Mark {
                    style: RGBColor(170, 170, 170).stroke_width(1),
                    dash: None,
                    dots: s.dots,
                }
            };
            // Only a labelled series may have a legend entry: plotters lists every series
            // with a legend mark, named or not.
            let label = (s.highlight && beside.is_none()).then(|| s.name.clone());
            if s.highlight {
                marks.push((s.name.as_str(), mark));
            }
            let style = mark.style;
            if s.dots {
                let dot = style.filled();
                let drawn = chart.draw_series(s.points.iter().map(|&p| Circle::new(p, 2, dot)))?;
                if let Some(label) = label {
                    drawn
                        .label(label)
                        .legend(move |(x, y)| Circle::new((x + 9, y), 3, dot));
                }
            } else if let Some((dash, gap)) = mark.dash {
                let line = DashedLineSeries::new(s.points.iter().copied(), dash, gap, style);
                let drawn = chart.draw_series(line)?;
                if let Some(label) = label {
                    drawn.label(label).legend(move |(x, y)| {
                        DashedPathElement::new(vec![(x, y), (x + 18, y)], dash, gap, style)
                    });
                }
            } else {
                let drawn = chart.draw_series(LineSeries::new(s.points.iter().copied(), style))?;
                if let Some(label) = label {
                    drawn
                        .label(label)
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
                }
            }
        }
        let curves = Occupancy::of(&chart, &plot.series, &[]);
        let legend_box = match beside {
            Some(_) => None,
            None => legend_place(&chart, &names, &curves),
        };
        name_grey_lines(&mut chart, &plot.series, legend_box, &curves)?;
        if let Some(legend_box) = legend_box {
            draw_legend(&mut chart, legend_box)?;
        }
        if let Some(column) = beside {
            let top = chart.plotting_area().get_pixel_range().1.start;
            draw_legend_beside(&column, &marks, top - column.get_base_pixel().1)?;
        }
    }
    root.present()
}

/// A panel's chart: data coordinates across and up.
type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A panel on `area` titled `text[0]`, its axes labelled `text[1]` (across) and `text[2]`
/// (up) over `xs` × `ys`, drawn with its grid.
fn axes<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, plotters::coord::Shift>,
    text: [&str; 3],
    xs: std::ops::Range<f64>,
    ys: std::ops::Range<f64>,
) -> Result<Chart<'a, DB>, DrawingAreaErrorKind<DB::ErrorType>> {
    let mut chart = ChartBuilder::on(area)
        .caption(text[0], TITLE_FONT)
        .margin(MARGIN_PX)
        .x_label_area_size(X_LABEL_AREA_PX)
        .y_label_area_size(Y_LABEL_AREA_PX)
        .build_cartesian_2d(xs, ys)?;
    chart
        .configure_mesh()
        .x_desc(text[1])
        .y_desc(text[2])
        .x_label_formatter(&tick_label)
        .y_label_formatter(&tick_label)
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .draw()?;
    Ok(chart)
}

/// The chart's legend, in the box `place` ([`legend_place`]).
fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    place: PixelBox,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (xs, ys) = chart.plotting_area().get_pixel_range();
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::Coordinate(
            place.0 + LEGEND_PAD_PX - xs.start,
            place.1 + LEGEND_PAD_PX - ys.start,
        ))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", LEGEND_FONT_PX))
        .draw()
}

/// How a series is drawn, and its legend entry's mark: a line (dashed or not) or a dot.
#[derive(Clone, Copy)]
struct Mark {
    style: ShapeStyle,
    dash: Option<(i32, i32)>,
    dots: bool,
}

/// The names a panel's legend lists: its highlighted series', none for a panel of one curve
/// that its title names.
fn legend_names(plot: &Plot) -> Vec<&str> {
    let named_by_title = plot.series.len() == 1 && plot.series[0].name == plot.title;
    match named_by_title {
        true => vec![],
        false => plot
            .series
            .iter()
            .filter(|s| s.highlight)
            .map(|s| s.name.as_str())
            .collect(),
    }
}

/// The size (px) of a legend of `names`, as plotters draws one: the text in
/// [`LEGEND_FONT_PX`], a 30 px mark area and 10 px margins around it. `None` if the built-in
/// font could not measure them.
fn legend_size(names: &[&str]) -> Option<(i32, i32)> {
    let font: TextStyle = ("sans-serif", LEGEND_FONT_PX).into_font().into();
    let (w, h) = text_size(&font, names)?;
    Some((w + 30 + 20, h + 20))
}

/// The width (px) of a column right of the panel on `area` for the legend of `names`, when
/// even its best place inside the plotting area ([`legend_place`]) would cover a highlighted
/// curve — a dozen fibres' strains near zero leave no corner free; `None` when it covers none,
/// or when the column would take more than half the panel. The panel is laid out once, on a
/// scratch bitmap, to find out: plotters places its plotting area alike on every backend.
fn legend_column_px<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    plot: &Plot,
    names: &[&str],
    xs: std::ops::Range<f64>,
    ys: std::ops::Range<f64>,
) -> Option<i32> {
    if names.is_empty() {
        return None;
    }
    let (w, h) = area.dim_in_pixel();
    let mut scratch = vec![0u8; w as usize * h as usize * 3];
    let trial = BitMapBackend::with_buffer(&mut scratch, (w, h)).into_drawing_area();
    let (xs, ys) = match plot.equal_axes {
        true => to_scale(&trial, &plot.title, xs, ys),
        false => (xs, ys),
    };
    let chart = axes(&trial, [&plot.title, &plot.x_label, &plot.y_label], xs, ys).ok()?;
    let curves = Occupancy::of(&chart, &plot.series, &[]);
    let inside = legend_place(&chart, names, &curves)?;
    if curves.count(&curves.highlighted, &inside) == 0 {
        return None;
    }
    let column = legend_size(names)?.0 + 2 * LEGEND_PAD_PX + MARGIN_PX;
    (2 * column <= w as i32).then_some(column)
}

/// A legend of `marks` in `column`, right of a panel, its top at `top` px (the plotting
/// area's), laid out as plotters lays out the legends inside a panel.
fn draw_legend_beside<DB: DrawingBackend>(
    column: &DrawingArea<DB, plotters::coord::Shift>,
    marks: &[(&str, Mark)],
    top: i32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let names: Vec<&str> = marks.iter().map(|(name, _)| *name).collect();
    let Some((w, h)) = legend_size(&names) else {
        return Ok(());
    };
    let left = LEGEND_PAD_PX;
    column.draw(&Rectangle::new(
        [(left, top), (left + w, top + h)],
        WHITE.filled(),
    ))?;
    column.draw(&Rectangle::new([(left, top), (left + w, top + h)], BLACK))?;
    let row = f64::from(h - 20) / marks.len().max(1) as f64;
    let font = ("sans-serif", LEGEND_FONT_PX)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    for (k, (name, mark)) in marks.iter().enumerate() {
        let y = top + 10 + (row * (k as f64 + 0.5)).round() as i32;
        let x = left + 10;
        let line = vec![(x, y), (x + 18, y)];
        match (mark.dots, mark.dash) {
            (true, _) => column.draw(&Circle::new((x + 9, y), 3, mark.style.filled()))?,
            (false, Some((dash, gap))) => {
                column.draw(&DashedPathElement::new(line, dash, gap, mark.style))?
            }
            (false, None) => column.draw(&PathElement::new(line, mark.style))?,
        }
        column.draw(&Text::new(name.to_string(), (x + 30, y), font.clone()))?;
    }
    Ok(())
}

/// A panel's title font, and the margin and label areas (px) around its plotting area.
const TITLE_FONT: (&str, u32) = ("sans-serif", 18);
const MARGIN_PX: i32 = 12;
const X_LABEL_AREA_PX: i32 = 40;
const Y_LABEL_AREA_PX: i32 = 60;

/// `xs` and `ys` widened about their middles so that one unit spans as many pixels across as
/// up in the plotting area a panel titled `title` will have on `area` (plotters lays it out
/// inside the margin, below the title and its padding, right of and above the label areas).
fn to_scale<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    xs: std::ops::Range<f64>,
    ys: std::ops::Range<f64>,
) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let (w, h) = area.dim_in_pixel();
    let font: TextStyle = TITLE_FONT.into_font().into();
    let title_px = area
        .estimate_text_size(title, &font)
        .map_or(0, |(_, h)| h as i32);
    let title_block = title_px + 2 * (title_px / 2).min(5);
    let width = f64::from((w as i32 - 2 * MARGIN_PX - Y_LABEL_AREA_PX).max(1));
    let height = f64::from((h as i32 - 2 * MARGIN_PX - title_block - X_LABEL_AREA_PX).max(1));
    let per_pixel = ((xs.end - xs.start) / width).max((ys.end - ys.start) / height);
    let widened = |r: std::ops::Range<f64>, pixels: f64| {
        let (middle, half) = ((r.start + r.end) / 2.0, per_pixel * pixels / 2.0);
        (middle - half)..(middle + half)
    };
    (widened(xs, width), widened(ys, height))
}

/// A tick's value without the zeros plotters pads it with (20, not 20.0; 0.5, not 0.50):
/// ticks are round numbers, and six decimals hold any a panel of these plots needs.
fn tick_label(value: &f64) -> String {
    let text = format!("{value:.6}");
    let text = text.trim_end_matches('0').trim_end_matches('.');
    match text {
        "-0" => "0".to_string(),
        _ => text.to_string(),
    }
}

/// The legends' font size (px), which [`legend_place`] measures with.
const LEGEND_FONT_PX: u32 = 13;

/// The step (px) of the scan for a legend's place where no edge or corner is clear.
const LEGEND_SCAN_PX: usize = 8;

/// The clear pixels kept around a legend or a grey curve's name.
const LEGEND_PAD_PX: i32 = 3;

/// A rectangle in the backend's pixels: left, top, right, bottom.
type PixelBox = (i32, i32, i32, i32);

/// Which pixels of a panel's plotting area its curves pass through, as summed-area tables
/// (one entry more than the area in each direction), so that any box's count is four reads.
struct Occupancy {
    /// The area's left and top pixel and its width.
    origin: (i32, i32),
    width: usize,
    height: usize,
    /// Highlighted curves' pixels counted four times, grey ones once: a legend over a grey
    /// curve hides less than one over a curve the legend names.
    weighted: Vec<u32>,
    highlighted: Vec<u32>,
}

impl Occupancy {
    /// The pixels of `series`' curves, and every pixel of the rectangles `filled` (data
    /// coordinates: two opposite corners), such as bars, counted as highlighted.
    fn of<DB: DrawingBackend>(
        chart: &Chart<DB>,
        series: &[Series],
        filled: &[[(f64, f64); 2]],
    ) -> Self {
        let (xs, ys) = chart.plotting_area().get_pixel_range();
        let (width, height) = (
            (xs.end - xs.start).max(0) as usize,
            (ys.end - ys.start).max(0) as usize,
        );
        let mut weighted = vec![0u32; width * height];
        let mut highlighted = vec![0u32; width * height];
        let mut mark = |(x, y): (i32, i32), highlight: bool| {
            let (x, y) = (x - xs.start, y - ys.start);
            if x < 0 || y < 0 || x as usize >= width || y as usize >= height {
                return;
            }
            let at = y as usize * width + x as usize;
            weighted[at] += if highlight { 4 } else { 1 };
            highlighted[at] += u32::from(highlight);
        };
        for s in series {
            let pixels: Vec<(i32, i32)> = s
                .points
                .iter()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .map(|p| chart.backend_coord(p))
                .collect();
            if s.dots || pixels.len() == 1 {
                pixels.iter().for_each(|&p| mark(p, s.highlight));
                continue;
            }
            for pair in pixels.windows(2) {
                let (a, b) = (pair[0], pair[1]);
                let steps = (b.0 - a.0).abs().max((b.1 - a.1).abs()).clamp(1, 10_000);
                for step in 0..steps {
                    let t = f64::from(step) / f64::from(steps);
                    let along =
                        |from: i32, to: i32| from + (f64::from(to - from) * t).round() as i32;
                    mark((along(a.0, b.0), along(a.1, b.1)), s.highlight);
                }
            }
            if let Some(&last) = pixels.last() {
                mark(last, s.highlight);
            }
        }
        for [a, b] in filled {
            let (a, b) = (chart.backend_coord(a), chart.backend_coord(b));
            let clip = |v: i32, range: &std::ops::Range<i32>| v.clamp(range.start, range.end);
            for y in clip(a.1.min(b.1), &ys)..clip(a.1.max(b.1), &ys) {
                for x in clip(a.0.min(b.0), &xs)..clip(a.0.max(b.0), &xs) {
                    mark((x, y), true);
                }
            }
        }
        Self {
            origin: (xs.start, ys.start),
            width,
            height,
            weighted: summed_area(&weighted, width, height),
            highlighted: summed_area(&highlighted, width, height),
        }
    }

    /// The counts of `table` inside `b` (clipped to the area).
    fn count(&self, table: &[u32], b: &PixelBox) -> u32 {
        let clip = |v: i32, origin: i32, size: usize| (v - origin).clamp(0, size as i32) as usize;
        let (l, r) = (
            clip(b.0, self.origin.0, self.width),
            clip(b.2, self.origin.0, self.width),
        );
        let (t, u) = (
            clip(b.1, self.origin.1, self.height),
            clip(b.3, self.origin.1, self.height),
        );
        let at = |x: usize, y: usize| table[y * (self.width + 1) + x];
        at(r, u) + at(l, t) - at(l, u) - at(r, t)
    }
}

/// The summed-area table of a `width` × `height` grid: entry (x, y) of the
/// (`width` + 1) × (`height` + 1) answer holds the sum over every cell left of x and above y.
fn summed_area(cells: &[u32], width: usize, height: usize) -> Vec<u32> {
    let mut table = vec![0u32; (width + 1) * (height + 1)];
    for y in 0..height {
        let mut row = 0;
        for x in 0..width {
            row += cells[y * width + x];
            table[(y + 1) * (width + 1) + x + 1] = table[y * (width + 1) + x + 1] + row;
        }
    }
    table
}

/// The size (px) `lines` take in `font`, as plotters lays them out; `None` if the built-in
/// font could not measure them.
pub(crate) fn text_size(font: &TextStyle, lines: &[&str]) -> Option<(i32, i32)> {
    let mut text = plotters::element::MultiLineText::<_, &str>::new((0, 0), font);
    for line in lines {
        text.push_line(*line);
    }
    text.estimate_dimension().ok()
}

/// Where to draw the legend of `names` (in [`LEGEND_FONT_PX`]), padded by
/// [`LEGEND_PAD_PX`]: the place over the fewest of the curves' pixels (highlighted ones weigh
/// more), first of equals the eight places along the plotting area's corners and edges in the
/// order upper right, upper left, lower right, lower left, the edges' middles, then those of a
/// scan of the whole area every [`LEGEND_SCAN_PX`]. `None` without names, or if the built-in
/// font could not measure them.
fn legend_place<DB: DrawingBackend>(
    chart: &Chart<DB>,
    names: &[&str],
    curves: &Occupancy,
) -> Option<PixelBox> {
    if names.is_empty() {
        return None;
    }
    let (w, h) = legend_size(names)?;
    let (xs, ys) = chart.plotting_area().get_pixel_range();
    let (left, centre, right) = (xs.start + 5, (xs.start + xs.end - w) / 2, xs.end - w - 5);
    let (top, middle, bottom) = (ys.start + 5, (ys.start + ys.end - h) / 2, ys.end - h - 5);
    let pad = LEGEND_PAD_PX;
    let places = [
        (right, top),
        (left, top),
        (right, bottom),
        (left, bottom),
        (right, middle),
        (left, middle),
        (centre, top),
        (centre, bottom),
    ];
    let anywhere = (left..=right.max(left))
        .step_by(LEGEND_SCAN_PX)
        .flat_map(|x| {
            (top..=bottom.max(top))
                .step_by(LEGEND_SCAN_PX)
                .map(move |y| (x, y))
        });
    places
        .into_iter()
        .chain(anywhere)
        .map(|(x, y)| (x - pad, y - pad, x + w + pad, y + h + pad))
        .min_by_key(|b| curves.count(&curves.weighted, b))
}

/// Each grey series' name above its highest point where it overlaps neither the legend, nor
/// a name already placed, nor a highlighted curve, else below its highest such point, else,
/// clear of the legend and the names alone, above or below the point where it covers the
/// fewest pixels of highlighted curves (the last of equal points first, above before below),
/// in grey; a series with no such point goes unnamed. The legend lists only the
/// highlighted series, and a grey curve rising to 100 N should say which structure it is.
fn name_grey_lines<DB: DrawingBackend>(
    chart: &mut Chart<DB>,
    series: &[Series],
    legend: Option<PixelBox>,
    curves: &Occupancy,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let font = ("sans-serif", GREY_NAME_FONT_PX).into_font();
    let (xs, ys) = chart.plotting_area().get_pixel_range();
    let mut placed: Vec<PixelBox> = legend.into_iter().collect();
    for s in series.iter().filter(|s| !s.highlight && !s.name.is_empty()) {
        let Some((width, height)) = text_size(&font.clone().into(), &[&s.name]) else {
            continue;
        };
        // The name's box beside a point, padded, above it or below it: left of it where it
        // would run past the right edge.
        let beside = |point: &(f64, f64), below: bool| {
            let (x, y) = chart.backend_coord(point);
            let (left, h_pos) = if x + width > xs.end {
                (x - width, HPos::Right)
            } else {
                (x, HPos::Left)
            };
            let pad = LEGEND_PAD_PX;
            let (top, bottom, v_pos) = match below {
                false => (y - height - pad, y, VPos::Bottom),
                true => (y, y + height + pad, VPos::Top),
            };
            ((left - pad, top, left + width + pad, bottom), h_pos, v_pos)
        };
        let apart = |b: &PixelBox| {
            b.1 >= ys.start
                && b.3 <= ys.end
                && placed
                    .iter()
                    .all(|p| b.0 >= p.2 || p.0 >= b.2 || b.1 >= p.3 || p.1 >= b.3)
        };
        let mut highest_first: Vec<&(f64, f64)> =
            s.points.iter().filter(|p| p.1.is_finite()).collect();
        highest_first.reverse();
        highest_first.sort_by(|a, b| b.1.total_cmp(&a.1));
        let above: Vec<_> = highest_first
            .iter()
            .map(|p| (*p, beside(p, false)))
            .collect();
        let below: Vec<_> = highest_first
            .iter()
            .map(|p| (*p, beside(p, true)))
            .collect();
        let clear = |b: &PixelBox| apart(b) && curves.count(&curves.highlighted, b) == 0;
        // Below a point only where no point has room above: a level line that a highlighted
        // curve runs along, such as a slack length, is then named beneath it.
        let Some(&(point, (text_box, h_pos, v_pos))) = above
            .iter()
            .chain(&below)
            .find(|(_, (b, _, _))| clear(b))
            .or_else(|| {
                above
                    .iter()
                    .chain(&below)
                    .filter(|(_, (b, _, _))| apart(b))
                    .min_by_key(|(_, (b, _, _))| curves.count(&curves.highlighted, b))
            })
        else {
            continue;
        };
        placed.push(text_box);
        let style = font
            .clone()
            .color(&RGBColor(110, 110, 110))
            .pos(Pos::new(h_pos, v_pos));
        chart.draw_series(std::iter::once(Text::new(s.name.clone(), *point, style)))?;
    }
    Ok(())
}

/// The grey curves' names' font size (px).
const GREY_NAME_FONT_PX: u32 = 11;

/// Something drawn the same way on any plotters backend.
trait Drawing {
    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>;
}

/// Draw `drawing` at `size` pixels, once into a bitmap (PNG) and once as SVG.
fn picture(drawing: &impl Drawing, size: (u32, u32)) -> Picture {
    register_font();
    let mut svg = String::new();
    drawing
        .draw(SVGBackend::with_string(&mut svg, size).into_drawing_area())
        .expect("drawing into a string cannot fail");
    Picture {
        png: png(drawing, size),
        svg,
    }
}

/// Draw `drawing` at `size` pixels into a PNG.
fn png(drawing: &impl Drawing, size: (u32, u32)) -> Vec<u8> {
    register_font();
    let mut buffer = vec![0u8; (size.0 * size.1 * 3) as usize];
    drawing
        .draw(
            BaselineText::new(BitMapBackend::with_buffer(&mut buffer, size))
                .expect("the built-in font loads")
                .into_drawing_area(),
        )
        .expect("drawing into memory cannot fail");
    let image = image::RgbImage::from_raw(size.0, size.1, buffer).expect("buffer of the size");
    crate::io::picture::png(&image)
}

/// A triangle's corners in a picture's plane (data units).
pub type Triangle = [(f64, f64); 3];

/// Filled triangles drawn to scale, for pieces of a mesh seen along an axis: each group in its
/// own colour with a legend entry, named points as black dots, and short notes centred at
/// points.
pub struct Shapes {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub groups: Vec<(String, Vec<Triangle>)>,
    pub marks: Vec<(String, Vec<(f64, f64)>)>,
    pub notes: Vec<(String, (f64, f64))>,
}

impl Drawing for Shapes {
    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        root.fill(&WHITE)?;
        let corners = || self.groups.iter().flat_map(|(_, t)| t.iter().flatten());
        let xs = range(corners().map(|p| p.0));
        let ys = range(corners().map(|p| p.1));
        let (xs, ys) = to_scale(&root, &self.title, xs, ys);
        let mut chart = axes(&root, [&self.title, &self.x_label, &self.y_label], xs, ys)?;
        for (k, (name, triangles)) in self.groups.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            chart
                .draw_series(
                    triangles
                        .iter()
                        .map(|t| Polygon::new(t.to_vec(), colour.filled())),
                )?
                .label(name)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled())
                });
        }
        let black = BLACK.filled();
        for (name, points) in &self.marks {
            chart
                .draw_series(points.iter().map(|&p| Circle::new(p, 3, black)))?
                .label(name)
                .legend(move |(x, y)| Circle::new((x + 6, y), 3, black));
        }
        let note = ("sans-serif", 11)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Center));
        chart.draw_series(
            self.notes
                .iter()
                .map(|(text, at)| Text::new(text.clone(), *at, note.clone())),
        )?;
        // The legend keeps off the shapes: their corners stand for them.
        let footprint: Vec<Series> = self
            .groups
            .iter()
            .map(|(name, triangles)| Series {
                name: name.clone(),
                points: triangles.iter().flatten().copied().collect(),
                highlight: true,
                dots: true,
            })
            .collect();
        let names: Vec<&str> = self
            .groups
            .iter()
            .map(|(n, _)| n.as_str())
            .chain(self.marks.iter().map(|(n, _)| n.as_str()))
            .collect();
        let curves = Occupancy::of(&chart, &footprint, &[]);
        if let Some(place) = legend_place(&chart, &names, &curves) {
            draw_legend(&mut chart, place)?;
        }
        root.present()
    }
}

/// Draw `shapes` at `size` pixels into a PNG.
pub fn render_shapes(shapes: &Shapes, size: (u32, u32)) -> Vec<u8> {
    png(shapes, size)
}

struct Lines<'a> {
    plots: &'a [Plot],
    columns: usize,
}

impl Drawing for Lines<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        draw(root, self.plots, self.columns)
    }
}

/// Draw `plots` in a grid of `columns`, `panel` pixels each.
pub fn render(plots: &[Plot], columns: usize, panel: (u32, u32)) -> Picture {
    let columns = columns.max(1);
    let rows = plots.len().div_ceil(columns).max(1) as u32;
    picture(
        &Lines { plots, columns },
        (panel.0 * columns as u32, panel.1 * rows),
    )
}

fn draw_bars<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    y_label: &str,
    categories: &[String],
    series: &[(&str, Vec<f64>)],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let n = categories.len().max(1);
    let top = series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .fold(0.0, f64::max)
        * 1.1
        + 1e-3;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, TITLE_FONT)
        .margin(MARGIN_PX)
        .x_label_area_size(X_LABEL_AREA_PX)
        .y_label_area_size(Y_LABEL_AREA_PX)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), 0.0..top)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n)
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                categories.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc(y_label)
        .y_label_formatter(&tick_label)
        .label_style(("sans-serif", 12))
        .axis_desc_style(("sans-serif", 14))
        .draw()?;
    let width = 0.8 / series.len().max(1) as f64;
    let mut bars = vec![];
    for (k, (name, values)) in series.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let corners: Vec<[(f64, f64); 2]> = values
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let x0 = i as f64 - 0.4 + k as f64 * width;
                [(x0, 0.0), (x0 + width * 0.9, *v)]
            })
            .collect();
        chart
            .draw_series(
                corners
                    .iter()
                    .map(|&corners| Rectangle::new(corners, colour.filled())),
            )?
            .label(*name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled()));
        bars.extend(corners);
    }
    let names: Vec<&str> = series.iter().map(|(name, _)| *name).collect();
    let covered = Occupancy::of(&chart, &[], &bars);
    if let Some(place) = legend_place(&chart, &names, &covered) {
        draw_legend(&mut chart, place)?;
    }
    root.present()
}

struct Bars<'a> {
    title: &'a str,
    y_label: &'a str,
    categories: &'a [String],
    series: &'a [(&'a str, Vec<f64>)],
}

impl Drawing for Bars<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        draw_bars(root, self.title, self.y_label, self.categories, self.series)
    }
}

/// A grouped bar chart: one group of bars per category, one bar per series.
pub fn bars(
    title: &str,
    y_label: &str,
    categories: &[String],
    series: &[(&str, Vec<f64>)],
    size: (u32, u32),
) -> Picture {
    picture(
        &Bars {
            title,
            y_label,
            categories,
            series,
        },
        size,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_constant_series_gets_a_range_of_its_size() {
        let constant = range([0.5, 0.5, 0.5].into_iter());
        assert!((constant.start - 0.475).abs() < 1e-12 && (constant.end - 0.525).abs() < 1e-12);
        assert_eq!(range([0.0, 0.0].into_iter()), -1e-3..1e-3);
        let varied = range([1.0, 3.0].into_iter());
        assert!((varied.start - 0.9).abs() < 1e-12 && (varied.end - 3.1).abs() < 1e-12);
    }

    /// A curve from 0° to 130° (one point a degree).
    fn line(name: &str, highlight: bool, f: fn(f64) -> f64) -> Series {
        Series {
            name: name.into(),
            points: (0..=130).map(|d| (f64::from(d), f(f64::from(d)))).collect(),
            highlight,
            dots: false,
        }
    }

    /// The SVG of one 900 × 560 panel of `series`.
    fn svg_of(title: &str, series: Vec<Series>) -> String {
        let plot = Plot {
            equal_axes: false,
            title: title.into(),
            x_label: "flexion (deg)".into(),
            y_label: "force (N)".into(),
            series,
        };
        render(&[plot], 1, (900, 560)).svg
    }

    /// Each text element of `svg` that reads `text`: its attributes and content.
    fn text_elements<'a>(svg: &'a str, text: &'a str) -> impl Iterator<Item = &'a str> {
        svg.split("<text").skip(1).filter(move |element| {
            let content = element.split_once('>').map_or("", |(_, c)| c);
            content.split('<').next().unwrap_or("").trim() == text
        })
    }

    /// The value of attribute `name` of a text element.
    fn attribute<'a>(element: &'a str, name: &str) -> &'a str {
        let value = element.split_once(&format!(" {name}=\"")).unwrap().1;
        value.split('"').next().unwrap()
    }

    /// The (x, y) attributes of each text element of `svg` that reads `text`.
    fn texts(svg: &str, text: &str) -> Vec<(f64, f64)> {
        let number = |element: &str, name: &str| attribute(element, name).parse().unwrap();
        text_elements(svg, text)
            .map(|element| (number(element, "x"), number(element, "y")))
            .collect()
    }

    #[test]
    fn grey_series_are_named_apart_from_each_other_and_off_highlighted_curves() {
        let series = vec![
            // Just above FFL's peak, 100 N at 130°, where its name would go.
            line("PCL", true, |_| 101.0),
            line("FFL", false, |d| d * 100.0 / 130.0),
            line("quiet", false, |_| 0.0),
            // One point, where "quiet" is named already (its last of equal highest points).
            Series {
                name: "twin".into(),
                points: vec![(130.0, 0.0)],
                highlight: false,
                dots: false,
            },
        ];
        let svg = svg_of("forces", series);
        let (ffl, quiet, twin) = (
            texts(&svg, "FFL"),
            texts(&svg, "quiet"),
            texts(&svg, "twin"),
        );
        // quiet is named at 130° against the right edge; FFL lower and left of its peak.
        assert!(
            ffl.len() == 1 && quiet.len() == 1 && ffl[0].0 < quiet[0].0 - 5.0,
            "{ffl:?} {quiet:?}"
        );
        // twin, with no room above its point, below it: at the same point as quiet's name,
        // but hung from it (plotters' SVG sets text by its top with dy 0.76em, by its bottom
        // with dy -0.5ex).
        let shift = |text| -> Vec<&str> {
            text_elements(&svg, text)
                .map(|element| attribute(element, "dy"))
                .collect()
        };
        assert!(twin.len() == 1 && twin[0] == quiet[0], "{twin:?} {quiet:?}");
        assert_eq!(
            (shift("twin"), shift("quiet")),
            (vec!["0.76em"], vec!["-0.5ex"])
        );
    }

    /// A level line with highlighted curves hugging it above on its right half and below on
    /// its left, and a third zigzagging across it everywhere: no place is clear, and its name
    /// goes where only the zigzag crosses it, not where the last resort used to put it
    /// (above its last point, over the curve hugging it there).
    #[test]
    fn a_name_with_no_clear_place_covers_the_fewest_curves() {
        let half = |name: &str, right: bool, y: f64| Series {
            name: name.into(),
            points: (0..=130)
                .map(f64::from)
                .filter(|d| (*d >= 65.0) == right)
                .map(|d| (d, y))
                .collect(),
            highlight: true,
            dots: false,
        };
        let series = vec![
            line("range", true, |d| d * 200.0 / 130.0 - 100.0),
            line("zigzag", true, |d| {
                6.0 * (d * std::f64::consts::PI / 10.0).sin()
            }),
            half("above right", true, 2.0),
            half("below left", false, -2.0),
            line("slack length", false, |_| 0.0),
        ];
        let svg = svg_of("strains", series);
        let named = text_elements(&svg, "slack length").collect::<Vec<_>>();
        assert_eq!(named.len(), 1, "named once");
        let x: f64 = attribute(named[0], "x").parse().unwrap();
        match attribute(named[0], "dy") {
            "-0.5ex" => assert!(
                x < 450.0,
                "above, at x = {x}: over the curve above the right half"
            ),
            "0.76em" => assert!(
                x > 500.0,
                "below, at x = {x}: over the curve below the left half"
            ),
            other => panic!("dy {other}"),
        }
    }

    #[test]
    fn the_legend_goes_where_the_curves_leave_room() {
        let legend_x = |f: fn(f64) -> f64| {
            let svg = svg_of(
                "forces",
                vec![line("ACL", true, f), line("PCL", true, |_| 0.0)],
            );
            let at = texts(&svg, "ACL");
            assert_eq!(at.len(), 1, "one legend entry");
            at[0]
        };
        // A rising curve fills the upper right, a falling one the upper left.
        let (rising, falling) = (legend_x(|d| d), legend_x(|d| 130.0 - d));
        assert!(
            rising.0 < 450.0 && falling.0 > 450.0,
            "{rising:?} {falling:?}"
        );
        assert!(
            rising.1 < 150.0 && falling.1 < 150.0,
            "{rising:?} {falling:?}"
        );
    }

    /// Twelve level curves, one every twelfth of the panel's height, leave no place inside
    /// for a legend of twelve: it goes right of the plotting area, past the end of the data,
    /// every entry in order.
    #[test]
    fn a_legend_that_would_cover_curves_goes_beside_them() {
        const LEVELS: [fn(f64) -> f64; 12] = [
            |_| 0.0,
            |_| 1.0,
            |_| 2.0,
            |_| 3.0,
            |_| 4.0,
            |_| 5.0,
            |_| 6.0,
            |_| 7.0,
            |_| 8.0,
            |_| 9.0,
            |_| 10.0,
            |_| 11.0,
        ];
        let names: Vec<String> = (0..12).map(|k| format!("fibre_{k}")).collect();
        let series = names
            .iter()
            .zip(LEVELS)
            .map(|(name, f)| line(name, true, f))
            .collect();
        let svg = svg_of("strains", series);
        // The plotting area's right edge: the x axis runs to 136.5, 130 and 5 % of it.
        let right_edge = |svg: &str| {
            let tick = |text: &str| texts(svg, text)[0].0;
            tick("120") + (tick("120") - tick("100")) * 16.5 / 20.0
        };
        let right_edge_beside = right_edge(&svg);
        let entries: Vec<(f64, f64)> = names.iter().map(|n| texts(&svg, n)[0]).collect();
        assert!(
            entries.iter().all(|e| e.0 > right_edge_beside),
            "{right_edge_beside} {entries:?}"
        );
        assert!(entries.windows(2).all(|p| p[1].1 > p[0].1), "{entries:?}");
        // Two of them leave room inside.
        let svg = svg_of(
            "strains",
            vec![line("low", true, |_| 0.0), line("high", true, |_| 11.0)],
        );
        let inside = texts(&svg, "low")[0].0;
        assert!(inside < right_edge(&svg), "{inside} {}", right_edge(&svg));
        assert!(
            right_edge(&svg) > right_edge_beside + 100.0,
            "the full width"
        );
    }

    /// A bar chart's legend keeps off the bars: left of bars rising to the right, right of
    /// bars falling.
    #[test]
    fn a_bar_chart_s_legend_keeps_off_its_bars() {
        let categories: Vec<String> = (0..10).map(|k| format!("group {k}")).collect();
        let legend_x = |values: Vec<f64>| {
            let svg = bars(
                "calibration",
                "force (N)",
                &categories,
                &[("target", values.clone()), ("achieved", values)],
                (900, 480),
            )
            .svg;
            texts(&svg, "target")[0].0
        };
        let rising = legend_x((1..=10).map(f64::from).collect());
        let falling = legend_x((1..=10).rev().map(f64::from).collect());
        assert!(rising < 450.0 && falling > 450.0, "{rising} {falling}");
    }

    #[test]
    fn a_curve_its_panel_s_title_names_has_no_legend() {
        let svg = svg_of("varus", vec![line("varus", true, |d| d)]);
        assert_eq!(texts(&svg, "varus").len(), 1, "the title alone");
        let svg = svg_of("angles", vec![line("varus", true, |d| d)]);
        assert_eq!(texts(&svg, "varus").len(), 1, "the legend");
    }

    /// On a wide panel a circle drawn to scale stays round: its pixels span as far across as
    /// up (within two pixels), where drawn to fill the panel it spans 2.6 times as far.
    #[test]
    fn a_circle_to_scale_is_round() {
        let extents = |equal_axes: bool| {
            let plot = Plot {
                // Titled by its one curve's name, so without a legend, whose mark is in its colour.
                title: "circle".into(),
                x_label: "Y (mm)".into(),
                y_label: "Z (mm)".into(),
                series: vec![Series {
                    name: "circle".into(),
                    points: (0..=360)
                        .map(|d| f64::from(d).to_radians())
                        .map(|t| (10.0 * t.cos(), 10.0 * t.sin()))
                        .collect(),
                    highlight: true,
                    dots: false,
                }],
                equal_axes,
            };
            let picture = render(&[plot], 1, (900, 400));
            let image = image::load_from_memory(&picture.png).unwrap().to_rgb8();
            let (mut lo, mut hi) = ((u32::MAX, u32::MAX), (0, 0));
            for (x, y, p) in image.enumerate_pixels() {
                if p.0 == [31, 119, 180] {
                    lo = (lo.0.min(x), lo.1.min(y));
                    hi = (hi.0.max(x), hi.1.max(y));
                }
            }
            (f64::from(hi.0 - lo.0), f64::from(hi.1 - lo.1))
        };
        let (across, up) = extents(true);
        assert!((across - up).abs() <= 2.0, "{across} × {up} px");
        let (across, up) = extents(false);
        assert!(across > 2.0 * up, "{across} × {up} px");
    }

    /// A square of two triangles on a wide panel is drawn square, filled in its group's
    /// colour, and its mark and note are drawn over it.
    #[test]
    fn shapes_are_drawn_to_scale_and_filled() {
        let shapes = Shapes {
            title: "square".into(),
            x_label: "Y (mm)".into(),
            y_label: "Z (mm)".into(),
            groups: vec![(
                "square".into(),
                vec![
                    [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)],
                    [(0.0, 0.0), (10.0, 10.0), (0.0, 10.0)],
                ],
            )],
            marks: vec![("centre".into(), vec![(5.0, 5.0)])],
            notes: vec![("1".into(), (2.0, 8.0))],
        };
        let png = render_shapes(&shapes, (900, 400));
        let image = image::load_from_memory(&png).unwrap().to_rgb8();
        let (mut lo, mut hi, mut filled) = ((u32::MAX, u32::MAX), (0, 0), 0);
        for (x, y, p) in image.enumerate_pixels() {
            // The legend's swatch is in the colour too; it lies right of the square.
            if p.0 == [31, 119, 180] && x < 700 {
                lo = (lo.0.min(x), lo.1.min(y));
                hi = (hi.0.max(x), hi.1.max(y));
                filled += 1;
            }
        }
        let (across, up) = (f64::from(hi.0 - lo.0), f64::from(hi.1 - lo.1));
        assert!((across - up).abs() <= 2.0, "{across} × {up} px");
        // Filled but for the mark and the note.
        assert!(
            f64::from(filled) > 0.95 * across * up,
            "{filled} of {across} × {up} px"
        );
        let black = |x: u32, y: u32| image.get_pixel(x, y).0 == [0, 0, 0];
        let middle = ((lo.0 + hi.0) / 2, (lo.1 + hi.1) / 2);
        assert!(black(middle.0, middle.1), "the centre's mark");
    }

    #[test]
    fn ticks_read_without_padded_zeros() {
        for (value, text) in [
            (20.0, "20"),
            (0.525, "0.525"),
            (0.5, "0.5"),
            (-2.5, "-2.5"),
            (-0.0, "0"),
            (0.1 + 0.2, "0.3"),
            (1500.0, "1500"),
        ] {
            assert_eq!(tick_label(&value), text);
        }
    }

    #[test]
    fn a_sine_is_drawn_with_its_axes() {
        let plot = Plot {
            equal_axes: false,
            title: "sine".into(),
            x_label: "angle (deg)".into(),
            y_label: "value (1)".into(),
            series: vec![Series {
                name: "sin".into(),
                points: (0..=360)
                    .map(|d| (f64::from(d), f64::from(d).to_radians().sin()))
                    .collect(),
                highlight: true,
                dots: false,
            }],
        };
        let picture = render(&[plot], 1, (500, 300));
        let image = image::load_from_memory(&picture.png).unwrap().to_rgb8();
        assert_eq!(image.dimensions(), (500, 300));
        let coloured = image.pixels().filter(|p| p.0 == [31, 119, 180]).count();
        assert!(coloured > 300, "{coloured} curve pixels");
        assert!(picture.svg.contains("angle (deg)") && picture.svg.contains("<polyline"));
    }

    /// Samples drawn as dots are not joined: three points far apart colour a few dozen
    /// pixels (three dots and the legend's), the same points as a line hundreds.
    #[test]
    fn samples_are_drawn_as_dots_not_joined() {
        let coloured = |dots: bool| {
            let plot = Plot {
                equal_axes: false,
                title: "trial".into(),
                x_label: "flexion (deg)".into(),
                y_label: "varus (deg)".into(),
                series: vec![Series {
                    name: "measured".into(),
                    points: vec![(0.0, 0.0), (50.0, 1.0), (100.0, 0.0)],
                    highlight: true,
                    dots,
                }],
            };
            let picture = render(&[plot], 1, (500, 300));
            let image = image::load_from_memory(&picture.png).unwrap().to_rgb8();
            let pixels = image.pixels().filter(|p| p.0 == [31, 119, 180]).count();
            (pixels, picture.svg)
        };
        let (dotted, svg) = coloured(true);
        assert!((20..100).contains(&dotted), "{dotted} dot pixels");
        // The axes are polylines too; none is in the series' colour.
        let joined_in_colour = |svg: &str| {
            svg.lines()
                .any(|l| l.contains("<polyline") && l.contains("#1F77B4"))
        };
        assert!(svg.contains("<circle") && !joined_in_colour(&svg));
        let (joined, svg) = coloured(false);
        assert!(joined > 300, "{joined} line pixels");
        assert!(joined_in_colour(&svg));
    }
}
