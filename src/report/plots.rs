//! Line plots of a run (plotters), each as PNG and SVG: the Grood–Suntay kinematics, the
//! ligament forces, the contact forces and the calibration. Text is set in DejaVu Sans, built
//! into the binary (`assets/fonts`, its licence beside it), so no system font is needed.

use plotters::prelude::*;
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
            let style = if s.highlight {
                let c = COLOURS[colour % COLOURS.len()];
                colour += 1;
                c.stroke_width(2)
            } else {
                RGBColor(170, 170, 170).stroke_width(1)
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
        if labelled {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .draw()?;
        }
    }
    root.present()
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
        .label_font(("sans-serif", 13))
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
