//! Line plots of a run (plotters), each as PNG and SVG: the Grood–Suntay kinematics, the
//! ligament forces, the contact forces and the calibration. Text is set in DejaVu Sans, built
//! into the binary (`assets/fonts`, its licence beside it), so no system font is needed.

use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::FontStyle;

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
}

/// A picture in both formats.
pub struct Picture {
    pub png: Vec<u8>,
    pub svg: String,
}

static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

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
        let mut chart = ChartBuilder::on(&area)
            .caption(&plot.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(xs, ys)?;
        chart
            .configure_mesh()
            .x_desc(&plot.x_label)
            .y_desc(&plot.y_label)
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 14))
            .draw()?;
        let mut colour = 0;
        let mut labelled = false;
        for s in &plot.series {
            let (style, dash) = if s.highlight {
                let c = COLOURS[colour % COLOURS.len()];
                let dash = DASHES[(colour / COLOURS.len()) % DASHES.len()];
                colour += 1;
                (c.stroke_width(2), dash)
            } else {
                (RGBColor(170, 170, 170).stroke_width(1), None)
            };
            // Only a labelled series may have a legend entry: plotters lists every series
            // with a legend mark, named or not.
            let label = s.highlight.then(|| s.name.clone());
            if s.dots {
                let dot = style.filled();
                let drawn = chart.draw_series(s.points.iter().map(|&p| Circle::new(p, 2, dot)))?;
                if let Some(label) = label {
                    drawn
                        .label(label)
                        .legend(move |(x, y)| Circle::new((x + 9, y), 3, dot));
                }
            } else if let Some((dash, gap)) = dash {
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
            labelled |= s.highlight;
        }
        let legend: Vec<&str> = plot
            .series
            .iter()
            .filter(|s| s.highlight)
            .map(|s| s.name.as_str())
            .collect();
        let legend_box = legend_box(&chart, &legend);
        name_grey_lines(&mut chart, &plot.series, legend_box)?;
        if labelled {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", LEGEND_FONT_PX))
                .draw()?;
        }
    }
    root.present()
}

/// The legends' font size (px), which [`legend_box`] measures with.
const LEGEND_FONT_PX: u32 = 13;

/// A rectangle in the backend's pixels: left, top, right, bottom.
type PixelBox = (i32, i32, i32, i32);

/// Where plotters will draw the legend of `names` (its default, the middle of the right edge,
/// in [`LEGEND_FONT_PX`]), padded by two pixels; `None` without names, or if the
/// built-in font could not measure them.
fn legend_box<DB: DrawingBackend>(
    chart: &ChartContext<DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    names: &[&str],
) -> Option<PixelBox> {
    if names.is_empty() {
        return None;
    }
    let font: TextStyle = ("sans-serif", LEGEND_FONT_PX).into_font().into();
    let mut text = plotters::element::MultiLineText::<_, &str>::new((0, 0), &font);
    for name in names {
        text.push_line(*name);
    }
    let (w, h) = text.estimate_dimension().ok()?;
    // plotters' legend: a 30 px mark area and 10 px margins around the text.
    let (w, h) = (w + 30 + 20, h + 20);
    let (xs, ys) = chart.plotting_area().get_pixel_range();
    let left = xs.end - w - 5;
    let top = ys.start + ((ys.end - ys.start) - h) / 2;
    Some((left - 2, top - 2, left + w + 2, top + h + 2))
}

/// Each grey series' name beside its highest point where it overlaps neither the legend nor
/// a name already placed, else beside the next highest point that does (the last of equal
/// ones first), in grey; a series with no such point goes unnamed. The legend lists only the
/// highlighted series, and a grey curve rising to 100 N should say which structure it is.
fn name_grey_lines<DB: DrawingBackend>(
    chart: &mut ChartContext<DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    series: &[Series],
    legend: Option<PixelBox>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    const HEIGHT_PX: i32 = 12;
    const CHAR_PX: i32 = 6;
    let (xs, ys) = chart.plotting_area().get_pixel_range();
    let mut placed: Vec<PixelBox> = legend.into_iter().collect();
    for s in series.iter().filter(|s| !s.highlight && !s.name.is_empty()) {
        let width = CHAR_PX * s.name.chars().count() as i32;
        // The name's box beside a point: left of it where it would run past the right edge.
        let beside = |point: &(f64, f64)| {
            let (x, y) = chart.backend_coord(point);
            let (left, anchor) = if x + width > xs.end {
                (x - width, HPos::Right)
            } else {
                (x, HPos::Left)
            };
            ((left, y - HEIGHT_PX, left + width, y), anchor)
        };
        let free = |b: &PixelBox| {
            b.1 >= ys.start
                && placed
                    .iter()
                    .all(|p| b.0 >= p.2 || p.0 >= b.2 || b.1 >= p.3 || p.1 >= b.3)
        };
        let mut highest_first: Vec<&(f64, f64)> =
            s.points.iter().filter(|p| p.1.is_finite()).collect();
        highest_first.reverse();
        highest_first.sort_by(|a, b| b.1.total_cmp(&a.1));
        let Some((point, (text_box, anchor))) = highest_first
            .into_iter()
            .map(|p| (p, beside(p)))
            .find(|(_, (b, _))| free(b))
        else {
            continue;
        };
        placed.push(text_box);
        let style = ("sans-serif", 11)
            .into_font()
            .color(&RGBColor(110, 110, 110))
            .pos(Pos::new(anchor, VPos::Bottom));
        chart.draw_series(std::iter::once(Text::new(s.name.clone(), *point, style)))?;
    }
    Ok(())
}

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
    let mut buffer = vec![0u8; (size.0 * size.1 * 3) as usize];
    drawing
        .draw(BitMapBackend::with_buffer(&mut buffer, size).into_drawing_area())
        .expect("drawing into memory cannot fail");
    let image = image::RgbImage::from_raw(size.0, size.1, buffer).expect("buffer of the size");
    let mut svg = String::new();
    drawing
        .draw(SVGBackend::with_string(&mut svg, size).into_drawing_area())
        .expect("drawing into a string cannot fail");
    Picture {
        png: crate::io::picture::png(&image),
        svg,
    }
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
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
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
        .label_style(("sans-serif", 12))
        .axis_desc_style(("sans-serif", 14))
        .draw()?;
    let width = 0.8 / series.len().max(1) as f64;
    for (k, (name, values)) in series.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        chart
            .draw_series(values.iter().enumerate().map(|(i, v)| {
                let x0 = i as f64 - 0.4 + k as f64 * width;
                Rectangle::new([(x0, 0.0), (x0 + width * 0.9, *v)], colour.filled())
            }))?
            .label(*name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", LEGEND_FONT_PX))
        .draw()?;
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

    #[test]
    fn grey_series_are_named_where_the_legend_and_other_names_leave_room() {
        let line = |name: &str, highlight: bool, f: fn(f64) -> f64| Series {
            name: name.into(),
            points: (0..=130).map(|d| (f64::from(d), f(f64::from(d)))).collect(),
            highlight,
            dots: false,
        };
        let series = vec![
            line("ACL", true, |d| 200.0 - d),
            // Its peak, 100 N at 130°, lies under the legend (the right edge's middle).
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
        let plot = Plot {
            title: "forces".into(),
            x_label: "flexion (deg)".into(),
            y_label: "force (N)".into(),
            series,
        };
        let svg = render(&[plot], 1, (900, 560)).svg;
        // The x attribute of each text element that reads `name`.
        let xs = |name: &str| -> Vec<f64> {
            svg.split("<text")
                .skip(1)
                .filter(|element| {
                    let content = element.split_once('>').map_or("", |(_, c)| c);
                    content.split('<').next().unwrap_or("").trim() == name
                })
                .map(|element| {
                    let x = element.split_once("x=\"").unwrap().1;
                    x.split('"').next().unwrap().parse().unwrap()
                })
                .collect()
        };
        assert_eq!((xs("ACL").len(), xs("twin").len()), (1, 0));
        let (ffl, quiet) = (xs("FFL"), xs("quiet"));
        // quiet is named at 130° against the right edge; FFL left of that, off the legend.
        assert!(
            ffl.len() == 1 && quiet.len() == 1 && ffl[0] < quiet[0] - 5.0,
            "{ffl:?} {quiet:?}"
        );
    }

    #[test]
    fn a_sine_is_drawn_with_its_axes() {
        let plot = Plot {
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
