//! Pictures of the knee model in its simulated poses: a sheet of orthographic views, one row
//! per view and one column per pose ([`sheet`]), or one picture per pose with the views one
//! above the other, the frames of an animation ([`frames`]). Each panel is a depth-buffered
//! rendering of the bodies' triangle meshes with every fibre drawn over it as a straight line
//! coloured by its tension, and tracked points (centres of pressure) with their paths.
//!
//! Rasterisation: each triangle facing the viewer, projected orthographically, fills the
//! pixels whose centres lie inside it (edge functions; a pixel on an edge belongs to both
//! triangles), the nearest surface to the viewer winning (a depth buffer). Every mesh is
//! closed and outward, so the triangles facing away are hidden and passed by (half the work).
//! The light at a vertex follows the angle between its area-weighted normal and the viewing
//! direction (a light at the eye: 0.3 + 0.7 |n · v|) and is interpolated across each
//! triangle (Gouraud shading), which hides the facets of a marching-cubes surface. Fibres are
//! drawn on top of every surface: a straight fibre that passes through bone stays visible, as
//! the model sees it. Captions are set with plotters in the built-in font.
//!
//! Units: scenes are in millimetres; a row's scale (pixels per mm) and centre are the same in
//! every column and every frame, so that what moves between them moved in the frame the row
//! names.

use image::{Rgb, RgbImage};
use nalgebra::{Isometry3, Point3, Vector3};
use plotters::prelude::*;
use rayon::prelude::*;

pub use crate::mesh::adjacency::vertex_normals;
use crate::mesh::TriMesh;

/// A mesh in a scene: `scene_from_mesh` takes its vertices into the scene's frame.
pub struct Solid<'a> {
    pub mesh: &'a TriMesh,
    /// Its unit vertex normals (mesh frame; [`vertex_normals`], computed once per mesh).
    pub normals: &'a [Vector3<f64>],
    pub scene_from_mesh: Isometry3<f64>,
    pub colour: Rgb<u8>,
    /// Whether the row's window must hold it (the articular tissues; the bones may run out of
    /// the picture).
    pub in_window: bool,
}

/// A fibre's straight line in the scene's frame and its tension (N); the window holds its ends.
pub struct Fibre {
    pub ends: [Point3<f64>; 2],
    pub tension_n: f64,
}

/// A point's path over the sweep and where it is in this scene (scene frame, mm), drawn over
/// the surfaces: the path thin, the point as a dot.
pub struct Track {
    /// What the point is, for the legend.
    pub label: String,
    pub path: Vec<Point3<f64>>,
    pub now: Option<Point3<f64>>,
    pub colour: Rgb<u8>,
}

/// One panel's content.
pub struct Scene<'a> {
    pub solids: Vec<Solid<'a>>,
    pub fibres: Vec<Fibre>,
    pub tracks: Vec<Track>,
    /// Lines of text in the panel's top-left corner.
    pub caption: Vec<String>,
}

/// An orthographic view direction in the scene's frame: `toward_viewer` and `up`, orthogonal
/// unit vectors; the image's right is up × toward_viewer, as a camera looking along
/// −`toward_viewer` sees it (not mirrored).
#[derive(Debug, Clone, Copy)]
pub struct View {
    pub toward_viewer: Vector3<f64>,
    pub up: Vector3<f64>,
}

impl View {
    fn right(&self) -> Vector3<f64> {
        self.up.cross(&self.toward_viewer)
    }

    /// (right, up, toward the viewer) coordinates of a point (mm).
    fn project(&self, p: &Point3<f64>) -> [f64; 3] {
        [
            p.coords.dot(&self.right()),
            p.coords.dot(&self.up),
            p.coords.dot(&self.toward_viewer),
        ]
    }
}

/// A row of the sheet: its title, its view and one scene per column.
pub struct Row<'a> {
    pub title: String,
    pub view: View,
    pub scenes: Vec<Scene<'a>>,
}

/// Panel size (pixels, square), the band above each row for its title and the legend's band.
pub const PANEL_PX: u32 = 300;
const TITLE_PX: u32 = 24;
const LEGEND_PX: u32 = 40;
/// Tension at which a fibre's colour saturates (N).
const FULL_COLOUR_N: f64 = 100.0;
const BACKGROUND: Rgb<u8> = Rgb([255, 255, 255]);

/// The sheet's size (pixels) for `rows` rows of `columns` panels.
pub fn sheet_size(rows: usize, columns: usize) -> (u32, u32) {
    (
        PANEL_PX * columns.max(1) as u32,
        (TITLE_PX + PANEL_PX) * rows as u32 + LEGEND_PX,
    )
}

/// Draw the sheet: every row's scenes side by side under the row's title, and a legend of the
/// fibres' and tracks' colours. Panels render in parallel; the picture does not depend on the
/// thread count.
pub fn sheet(rows: &[Row]) -> RgbImage {
    let windows: Vec<Window> = rows.iter().map(Window::of_row).collect();
    let backdrops = backdrops(rows, &windows);
    let panels: Vec<Vec<&Scene>> = rows.iter().map(|r| r.scenes.iter().collect()).collect();
    let rendered: Vec<RgbImage> = panel_slots(&panels)
        .par_iter()
        .map(|&(r, c)| backdrops[r].panel(panels[r][c], &rows[r].view, &windows[r]))
        .collect();
    assemble(rows, &panels, &windows, &rendered)
}

/// One picture per column of `rows`: that column of every row, one above the other (a
/// [`sheet_size`]`(rows, 1)` sheet), each row's window the same in every picture — the frames
/// of an animation. Every frame's panels render in parallel at once: a frame alone has too
/// few, of too unequal a cost, to keep the threads busy.
pub fn frames(rows: &[Row]) -> Vec<RgbImage> {
    let windows: Vec<Window> = rows.iter().map(Window::of_row).collect();
    let backdrops = backdrops(rows, &windows);
    let columns = rows.iter().map(|r| r.scenes.len()).min().unwrap_or(0);
    let jobs: Vec<(usize, usize)> = (0..columns)
        .flat_map(|c| (0..rows.len()).map(move |r| (r, c)))
        .collect();
    let mut rendered = jobs
        .par_iter()
        .map(|&(r, c)| backdrops[r].panel(&rows[r].scenes[c], &rows[r].view, &windows[r]))
        .collect::<Vec<RgbImage>>()
        .into_iter();
    let frames: Vec<(Vec<Vec<&Scene>>, Vec<RgbImage>)> = (0..columns)
        .map(|c| {
            let panels = rows.iter().map(|r| vec![&r.scenes[c]]).collect();
            (panels, rendered.by_ref().take(rows.len()).collect())
        })
        .collect();
    frames
        .par_iter()
        .map(|(panels, rendered)| assemble(rows, panels, windows.as_slice(), rendered))
        .collect()
}

/// Every panel's (row, column), row by row.
fn panel_slots(panels: &[Vec<&Scene>]) -> Vec<(usize, usize)> {
    panels
        .iter()
        .enumerate()
        .flat_map(|(r, scenes)| (0..scenes.len()).map(move |c| (r, c)))
        .collect()
}

/// The sheet of `panels` from their pictures (`rendered`, in [`panel_slots`] order), with the
/// titles, fibres, tracks and legend drawn over them.
fn assemble(
    rows: &[Row],
    panels: &[Vec<&Scene>],
    windows: &[Window],
    rendered: &[RgbImage],
) -> RgbImage {
    let columns = panels.iter().map(Vec::len).max().unwrap_or(0);
    let (width, height) = sheet_size(rows.len(), columns);
    let mut image = RgbImage::from_pixel(width, height, BACKGROUND);
    for (&(r, c), panel) in panel_slots(panels).iter().zip(rendered) {
        let (left, top) = panel_origin(r, c);
        image::imageops::replace(&mut image, panel, i64::from(left), i64::from(top));
    }
    let mut buffer = image.into_raw();
    overlay(&mut buffer, (width, height), rows, panels, windows);
    RgbImage::from_raw(width, height, buffer).expect("a buffer of the sheet's size")
}

/// The top-left pixel of the panel at `row`, `column` of a sheet.
pub fn panel_origin(row: usize, column: usize) -> (u32, u32) {
    (
        PANEL_PX * column as u32,
        (TITLE_PX + PANEL_PX) * row as u32 + TITLE_PX,
    )
}

/// A row's mapping from view coordinates (mm) to a panel's pixels: the square of side
/// `2 half_mm` about `centre` fills the panel.
struct Window {
    centre: [f64; 2],
    half_mm: f64,
}

impl Window {
    /// The square holding every in-window solid, fibre end and track of the row's scenes, 20 %
    /// wider.
    fn of_row(row: &Row) -> Self {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        let mut take = |p: &Point3<f64>| {
            let q = row.view.project(p);
            for a in 0..2 {
                lo[a] = lo[a].min(q[a]);
                hi[a] = hi[a].max(q[a]);
            }
        };
        for scene in &row.scenes {
            for solid in scene.solids.iter().filter(|s| s.in_window) {
                for v in &solid.mesh.vertices {
                    take(&(solid.scene_from_mesh * v));
                }
            }
            for fibre in &scene.fibres {
                fibre.ends.iter().for_each(&mut take);
            }
            for track in &scene.tracks {
                track.path.iter().for_each(&mut take);
            }
        }
        if !lo[0].is_finite() {
            return Self {
                centre: [0.0, 0.0],
                half_mm: 50.0,
            };
        }
        Self {
            centre: [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0],
            half_mm: 0.6 * (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1.0),
        }
    }

    /// Panel pixel coordinates (x right, y down) of view coordinates.
    fn pixel(&self, q: &[f64; 3]) -> [f64; 2] {
        let per_mm = f64::from(PANEL_PX) / (2.0 * self.half_mm);
        let half = f64::from(PANEL_PX) / 2.0;
        [
            half + (q[0] - self.centre[0]) * per_mm,
            half - (q[1] - self.centre[1]) * per_mm,
        ]
    }
}

/// A panel's pixels and depth buffer as drawn so far.
#[derive(Clone)]
struct Layer {
    image: RgbImage,
    /// Per pixel, row by row: the depth toward the viewer (mm) of the surface drawn there.
    depth: Vec<f64>,
}

impl Layer {
    fn empty() -> Self {
        let size = PANEL_PX as usize;
        Self {
            image: RgbImage::from_pixel(PANEL_PX, PANEL_PX, BACKGROUND),
            depth: vec![f64::NEG_INFINITY; size * size],
        }
    }

    /// `solid` drawn in, depth-buffered and Gouraud-shaded.
    fn draw(&mut self, solid: &Solid, view: &View, window: &Window) {
        let points: Vec<Point3<f64>> = solid
            .mesh
            .vertices
            .iter()
            .map(|v| solid.scene_from_mesh * v)
            .collect();
        let projected: Vec<[f64; 3]> = points.iter().map(|p| view.project(p)).collect();
        let pixels: Vec<[f64; 2]> = projected.iter().map(|q| window.pixel(q)).collect();
        let light: Vec<f64> = solid
            .normals
            .iter()
            .map(|n| {
                0.3 + 0.7
                    * (solid.scene_from_mesh.rotation * n)
                        .dot(&view.toward_viewer)
                        .abs()
            })
            .collect();
        for t in &solid.mesh.triangles {
            let corners = t.map(|v| Corner {
                pixel: pixels[v as usize],
                depth: projected[v as usize][2],
                light: light[v as usize],
            });
            fill_triangle(&mut self.image, &mut self.depth, corners, solid.colour);
        }
    }
}

/// What every panel of a row draws alike: the solids that stand still in the row's frame in
/// all its scenes — the body it is seen from, such as the femur in a view with the femur
/// fixed — drawn once, and which of each scene's solids they are. A panel starts from it and
/// draws the rest: the nearer surface wins either way, so only where two surfaces lie at
/// exactly the same depth could the drawing order show.
struct Backdrop {
    layer: Layer,
    still: Vec<bool>,
}

impl Backdrop {
    fn of_row(row: &Row, window: &Window) -> Self {
        let Some(first) = row.scenes.first() else {
            return Self {
                layer: Layer::empty(),
                still: vec![],
            };
        };
        let same = |a: &Solid, b: &Solid| {
            std::ptr::eq(a.mesh, b.mesh)
                && a.colour == b.colour
                // 1e-9 mm and 1e-9 rad: a body's pose composed with its inverse is the
                // identity only to rounding.
                && (a.scene_from_mesh.to_homogeneous() - b.scene_from_mesh.to_homogeneous())
                    .abs()
                    .max()
                    <= 1e-9
        };
        let still: Vec<bool> = (0..first.solids.len())
            .map(|i| {
                row.scenes.iter().all(|scene| {
                    scene.solids.len() == first.solids.len()
                        && same(&scene.solids[i], &first.solids[i])
                })
            })
            .collect();
        let mut layer = Layer::empty();
        for (solid, _) in first.solids.iter().zip(&still).filter(|(_, &s)| s) {
            layer.draw(solid, &row.view, window);
        }
        Self { layer, still }
    }

    /// `scene` (one of the row's) in one panel.
    fn panel(&self, scene: &Scene, view: &View, window: &Window) -> RgbImage {
        let mut layer = self.layer.clone();
        for (i, solid) in scene.solids.iter().enumerate() {
            if !self.still.get(i).copied().unwrap_or(false) {
                layer.draw(solid, view, window);
            }
        }
        layer.image
    }
}

/// Each row's [`Backdrop`], side by side.
fn backdrops(rows: &[Row], windows: &[Window]) -> Vec<Backdrop> {
    rows.par_iter()
        .zip(windows)
        .map(|(row, window)| Backdrop::of_row(row, window))
        .collect()
}

/// Twice the signed area of (a, b, p): positive when p is left of a → b (y down).
fn edge(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

/// A projected triangle corner: panel pixel coordinates, depth toward the viewer (mm) and light.
#[derive(Clone, Copy)]
struct Corner {
    pixel: [f64; 2],
    depth: f64,
    light: f64,
}

/// Fill the pixels of a triangle nearer than the depth buffer, its light interpolated
/// between the corners (Gouraud); nothing for a triangle facing away from the viewer.
fn fill_triangle(image: &mut RgbImage, depth: &mut [f64], corners: [Corner; 3], colour: Rgb<u8>) {
    let [a, b, c] = corners.map(|k| k.pixel);
    let area = edge(a, b, c);
    // Facing the viewer, an outward triangle runs counter-clockwise as the viewer sees it,
    // which with y down makes `edge` negative; zero or positive faces away.
    if area > -1e-12 {
        return;
    }
    // The pixels (inclusive) whose centres the triangle's box along `axis` may hold.
    let span = |axis: usize| {
        let (lo, hi) = [a, b, c]
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
                (l.min(p[axis]), h.max(p[axis]))
            });
        (
            lo.floor().max(0.0),
            hi.ceil().min(f64::from(PANEL_PX) - 1.0),
        )
    };
    let ((x0, x1), (y0, y1)) = (span(0), span(1));
    if x0 > x1 || y0 > y1 {
        return;
    }
    for y in y0 as usize..=y1 as usize {
        for x in x0 as usize..=x1 as usize {
            let p = [x as f64 + 0.5, y as f64 + 0.5];
            let weights = [
                edge(b, c, p) / area,
                edge(c, a, p) / area,
                edge(a, b, p) / area,
            ];
            if weights.iter().any(|&w| w < 0.0) {
                continue;
            }
            let mix = |f: fn(&Corner) -> f64| {
                weights
                    .iter()
                    .zip(&corners)
                    .map(|(w, k)| w * f(k))
                    .sum::<f64>()
            };
            let z = mix(|k| k.depth);
            let slot = &mut depth[y * PANEL_PX as usize + x];
            if z > *slot {
                *slot = z;
                let light = mix(|k| k.light);
                let shaded = colour.0.map(|v| (f64::from(v) * light).round() as u8);
                image.put_pixel(x as u32, y as u32, Rgb(shaded));
            }
        }
    }
}

/// A slack fibre's colour; a taut one's runs from orange at 0 N to dark red at
/// [`FULL_COLOUR_N`] and beyond.
fn fibre_colour(tension_n: f64) -> RGBColor {
    if tension_n <= 0.0 {
        return RGBColor(140, 140, 140);
    }
    let t = (tension_n / FULL_COLOUR_N).clamp(0.0, 1.0);
    let mix = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    RGBColor(mix(255.0, 120.0), mix(170.0, 0.0), 0)
}

/// The part of segment a–b inside [0, size]² (Liang–Barsky), if any.
fn clip(a: [f64; 2], b: [f64; 2], size: f64) -> Option<([f64; 2], [f64; 2])> {
    let d = [b[0] - a[0], b[1] - a[1]];
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    for axis in 0..2 {
        for (p, q) in [(-d[axis], a[axis]), (d[axis], size - a[axis])] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
    }
    let at = |t: f64| [a[0] + t * d[0], a[1] + t * d[1]];
    (t0 <= t1).then(|| (at(t0), at(t1)))
}

/// The fibres, tracks, captions, row titles and legend over the rendered panels (`buffer`:
/// RGB rows; `panels` as in [`compose`]).
fn overlay(
    buffer: &mut [u8],
    size: (u32, u32),
    rows: &[Row],
    panels: &[Vec<&Scene>],
    windows: &[Window],
) {
    super::plots::register_font();
    let root = super::baseline_text::BaselineText::new(BitMapBackend::with_buffer(buffer, size))
        .expect("the built-in font loads")
        .into_drawing_area();
    let font = |px: u32| ("sans-serif", px).into_font();
    let text = |s: &str, at: (i32, i32), px: u32, colour: RGBColor| {
        root.draw(&Text::new(s.to_string(), at, font(px).color(&colour)))
            .expect("drawing into memory cannot fail");
    };
    for (r, ((row, scenes), window)) in rows.iter().zip(panels).zip(windows).enumerate() {
        let top = ((TITLE_PX + PANEL_PX) * r as u32) as i32;
        text(&row.title, (8, top + 4), 16, BLACK);
        for (c, scene) in scenes.iter().enumerate() {
            let (left, panel_top) = panel_origin(r, c);
            let at = |p: [f64; 2]| {
                (
                    left as i32 + p[0].round() as i32,
                    panel_top as i32 + p[1].round() as i32,
                )
            };
            let mut fibres: Vec<&Fibre> = scene.fibres.iter().collect();
            // Slack ones first, then by tension: the most loaded on top.
            fibres.sort_by(|a, b| a.tension_n.total_cmp(&b.tension_n));
            for fibre in fibres {
                let [a, b] = fibre.ends.map(|p| window.pixel(&row.view.project(&p)));
                let Some((a, b)) = clip(a, b, f64::from(PANEL_PX)) else {
                    continue;
                };
                let width = if fibre.tension_n > 0.0 { 2 } else { 1 };
                let style = ShapeStyle::from(fibre_colour(fibre.tension_n)).stroke_width(width);
                root.draw(&PathElement::new(vec![at(a), at(b)], style))
                    .expect("drawing into memory cannot fail");
            }
            for track in &scene.tracks {
                let colour = RGBColor(track.colour.0[0], track.colour.0[1], track.colour.0[2]);
                let pixels: Vec<[f64; 2]> = track
                    .path
                    .iter()
                    .map(|p| window.pixel(&row.view.project(p)))
                    .collect();
                for pair in pixels.windows(2) {
                    if let Some((a, b)) = clip(pair[0], pair[1], f64::from(PANEL_PX)) {
                        root.draw(&PathElement::new(vec![at(a), at(b)], colour))
                            .expect("drawing into memory cannot fail");
                    }
                }
                if let Some(now) = &track.now {
                    let p = window.pixel(&row.view.project(now));
                    if clip(p, p, f64::from(PANEL_PX)).is_some() {
                        root.draw(&Circle::new(at(p), 6, WHITE.filled()))
                            .expect("drawing into memory cannot fail");
                        root.draw(&Circle::new(at(p), 4, colour.filled()))
                            .expect("drawing into memory cannot fail");
                    }
                }
            }
            for (i, line) in scene.caption.iter().enumerate() {
                let at = (left as i32 + 6, panel_top as i32 + 4 + 16 * i as i32);
                text(line, at, 13, BLACK);
            }
            if c > 0 {
                root.draw(&PathElement::new(
                    vec![
                        (left as i32, panel_top as i32),
                        (left as i32, (panel_top + PANEL_PX) as i32),
                    ],
                    ShapeStyle::from(RGBColor(220, 220, 220)),
                ))
                .expect("drawing into memory cannot fail");
            }
        }
    }
    // Two lines that fit one panel's width: the fibres' colours, then the tracks'.
    let top = size.1 as i32 - LEGEND_PX as i32 + 4;
    text("fibres", (6, top), 13, BLACK);
    let (ramp_left, ramp_width) = (50, 110);
    for i in 0..ramp_width {
        let tension = FULL_COLOUR_N * f64::from(i) / f64::from(ramp_width - 1);
        let x = ramp_left + i;
        root.draw(&Rectangle::new(
            [(x, top + 2), (x + 1, top + 12)],
            fibre_colour(tension.max(1e-9)).filled(),
        ))
        .expect("drawing into memory cannot fail");
    }
    text(
        &format!("0–{FULL_COLOUR_N:.0} N"),
        (ramp_left + ramp_width + 5, top),
        13,
        BLACK,
    );
    let slack_left = ramp_left + ramp_width + 68;
    root.draw(&PathElement::new(
        vec![(slack_left, top + 7), (slack_left + 20, top + 7)],
        ShapeStyle::from(fibre_colour(0.0)),
    ))
    .expect("drawing into memory cannot fail");
    text("slack", (slack_left + 24, top), 13, BLACK);
    let mut labels: Vec<(&str, Rgb<u8>)> = vec![];
    for track in panels.iter().flatten().flat_map(|s| &s.tracks) {
        if !labels.iter().any(|(l, _)| *l == track.label) {
            labels.push((&track.label, track.colour));
        }
    }
    let mut x = 6;
    for (label, colour) in labels {
        let colour = RGBColor(colour.0[0], colour.0[1], colour.0[2]);
        root.draw(&Circle::new((x + 4, top + 25), 4, colour.filled()))
            .expect("drawing into memory cannot fail");
        text(label, (x + 12, top + 18), 13, BLACK);
        x += 12 + 7 * label.chars().count() as i32 + 12;
    }
    root.present().expect("drawing into memory cannot fail");
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    fn solid_at<'a>(
        mesh: &'a TriMesh,
        normals: &'a [Vector3<f64>],
        at: Vector3<f64>,
        colour: Rgb<u8>,
    ) -> Solid<'a> {
        Solid {
            mesh,
            normals,
            scene_from_mesh: Isometry3::translation(at.x, at.y, at.z),
            colour,
            in_window: true,
        }
    }

    /// A scene of `solids` alone.
    fn scene_of(solids: Vec<Solid<'_>>) -> Scene<'_> {
        Scene {
            solids,
            fibres: vec![],
            tracks: vec![],
            caption: vec![],
        }
    }

    /// The scene's meshes alone in one panel.
    fn rasterise(scene: &Scene, view: &View, window: &Window) -> RgbImage {
        let mut layer = Layer::empty();
        for solid in &scene.solids {
            layer.draw(solid, view, window);
        }
        layer.image
    }

    fn front() -> View {
        View {
            toward_viewer: Vector3::z(),
            up: Vector3::y(),
        }
    }

    fn count(image: &RgbImage, colour: impl Fn(&Rgb<u8>) -> bool) -> usize {
        image.pixels().filter(|p| colour(p)).count()
    }

    #[test]
    fn a_sphere_fills_its_disc_lit_full_at_the_centre_and_dim_at_the_rim() {
        // A sphere of radius 10 mm alone in the row: the window is 24 mm across (20 % wider
        // than its 20 mm), so it covers a disc of 10/24 of the panel's width in radius; the
        // pixel at the centre faces the viewer (light 1), those at the rim are lit near 0.3.
        let sphere = shapes::icosphere(Point3::origin(), 10.0, 4);
        let colour = Rgb([200, 100, 50]);
        let normals = vertex_normals(&sphere);
        let scene = || scene_of(vec![solid_at(&sphere, &normals, Vector3::zeros(), colour)]);
        let row = Row {
            title: String::new(),
            view: front(),
            scenes: vec![scene()],
        };
        let window = Window::of_row(&row);
        assert!((window.half_mm - 12.0).abs() < 0.05, "{}", window.half_mm);
        let image = rasterise(&scene(), &front(), &window);
        let covered = count(&image, |p| *p != BACKGROUND) as f64;
        let radius_px = f64::from(PANEL_PX) * 10.0 / 24.0;
        let disc = std::f64::consts::PI * radius_px * radius_px;
        // The inscribed polyhedron's outline lies within 0.1 % of the radius at 4 levels.
        assert!(
            (covered / disc - 1.0).abs() < 0.01,
            "{covered} pixels vs {disc:.0}"
        );
        let centre = image.get_pixel(PANEL_PX / 2, PANEL_PX / 2).0;
        assert!(centre
            .iter()
            .zip(colour.0)
            .all(|(&c, full)| c.abs_diff(full) <= 2));
        let rim = image
            .get_pixel(PANEL_PX / 2 + radius_px as u32 - 2, PANEL_PX / 2)
            .0;
        assert!(f64::from(rim[0]) < 0.5 * 200.0, "{rim:?}");
    }

    #[test]
    fn the_nearer_surface_hides_the_farther_whatever_the_drawing_order() {
        let cube = shapes::cuboid(Point3::new(-5.0, -5.0, -5.0), Point3::new(5.0, 5.0, 5.0));
        let normals = vertex_normals(&cube);
        let near = Rgb([0, 200, 0]);
        let far = Rgb([0, 0, 200]);
        for order in [[0.0, -20.0], [-20.0, 0.0]] {
            let solids = order
                .iter()
                .map(|&z| {
                    let colour = if z == 0.0 { near } else { far };
                    solid_at(&cube, &normals, Vector3::new(0.0, 0.0, z), colour)
                })
                .collect();
            let window = Window {
                centre: [0.0, 0.0],
                half_mm: 10.0,
            };
            let image = rasterise(&scene_of(solids), &front(), &window);
            // Shaded, each keeps its hue: the near cube green only, the far one blue only.
            assert!(count(&image, |p| p.0[1] > 0) > 10_000, "{order:?}");
            assert_eq!(count(&image, |p| p.0[2] > 0 && p.0[0] == 0), 0, "{order:?}");
        }
    }

    /// A row's panels drawn over its backdrop are the panels drawn in full: the cube that
    /// stays put is drawn once, the one passing in front of it and behind it in every panel,
    /// and a solid that moves in one scene only is no backdrop.
    #[test]
    fn panels_over_a_backdrop_are_the_panels_drawn_in_full() {
        let cube = shapes::cuboid(Point3::new(-5.0, -5.0, -5.0), Point3::new(5.0, 5.0, 5.0));
        let normals = vertex_normals(&cube);
        let (still, moving) = (Rgb([0, 200, 0]), Rgb([0, 0, 200]));
        let scene = |x: f64, z: f64, still_x: f64| {
            scene_of(vec![
                solid_at(&cube, &normals, Vector3::new(still_x, 0.0, 0.0), still),
                solid_at(&cube, &normals, Vector3::new(x, 3.0, z), moving),
            ])
        };
        let row = Row {
            title: String::new(),
            view: front(),
            scenes: vec![
                scene(-6.0, 4.0, 0.0),
                scene(0.0, -4.0, 0.0),
                scene(6.0, 2.0, 0.0),
            ],
        };
        let window = Window::of_row(&row);
        let backdrop = Backdrop::of_row(&row, &window);
        assert_eq!(backdrop.still, [true, false]);
        for scene in &row.scenes {
            let full = rasterise(scene, &row.view, &window);
            assert!(backdrop.panel(scene, &row.view, &window) == full);
            assert!(count(&full, |p| *p == BACKGROUND) > 1000);
        }
        let nudged = Row {
            scenes: vec![scene(-6.0, 4.0, 0.0), scene(0.0, -4.0, 1e-6)],
            ..row
        };
        assert_eq!(Backdrop::of_row(&nudged, &window).still, [false, false]);
    }

    #[test]
    fn the_view_is_not_mirrored() {
        // Seen from +z with y up, +x is to the right, as a camera on the +z axis sees it.
        let view = front();
        let window = Window {
            centre: [0.0, 0.0],
            half_mm: 10.0,
        };
        let right = window.pixel(&view.project(&Point3::new(5.0, 0.0, 0.0)));
        let up = window.pixel(&view.project(&Point3::new(0.0, 5.0, 0.0)));
        assert!(right[0] > f64::from(PANEL_PX) / 2.0);
        assert!(up[1] < f64::from(PANEL_PX) / 2.0);
    }

    #[test]
    fn fibres_are_coloured_by_tension_and_clipped_to_the_panel() {
        assert_eq!(fibre_colour(0.0), RGBColor(140, 140, 140));
        assert_eq!(fibre_colour(1e-9), RGBColor(255, 170, 0));
        assert_eq!(fibre_colour(500.0), RGBColor(120, 0, 0));
        let (a, b) = clip([-50.0, 150.0], [350.0, 150.0], 300.0).unwrap();
        assert_eq!((a, b), ([0.0, 150.0], [300.0, 150.0]));
        assert!(clip([-50.0, -10.0], [350.0, -10.0], 300.0).is_none());
    }

    #[test]
    fn the_sheet_has_a_row_per_view_and_a_column_per_scene() {
        let cube = shapes::cuboid(Point3::new(-5.0, -5.0, -5.0), Point3::new(5.0, 5.0, 5.0));
        let normals = vertex_normals(&cube);
        let scene = || Scene {
            solids: vec![solid_at(
                &cube,
                &normals,
                Vector3::zeros(),
                Rgb([200, 100, 50]),
            )],
            fibres: vec![Fibre {
                ends: [Point3::new(-5.0, -5.0, 5.0), Point3::new(5.0, 5.0, 5.0)],
                tension_n: 50.0,
            }],
            tracks: vec![Track {
                label: "a point".into(),
                path: vec![Point3::new(-4.0, 0.0, 5.0), Point3::new(4.0, 0.0, 5.0)],
                now: Some(Point3::new(4.0, 0.0, 5.0)),
                colour: Rgb([20, 40, 140]),
            }],
            caption: vec!["a caption".into()],
        };
        let rows: Vec<Row> = (0..2)
            .map(|_| Row {
                title: "a view".into(),
                view: front(),
                scenes: (0..3).map(|_| scene()).collect(),
            })
            .collect();
        let image = sheet(&rows);
        assert_eq!(image.dimensions(), sheet_size(2, 3));
        assert_eq!(sheet_size(2, 3), (900, 2 * (24 + 300) + 40));
        let taut = fibre_colour(50.0);
        let drawn = count(&image, |p| p.0 == [taut.0, taut.1, taut.2]);
        assert!(drawn > 6 * 300, "{drawn} pixels of the fibre's colour");
        let track = count(&image, |p| p.0 == [20, 40, 140]);
        // Six dots of radius 4 (about 50 pixels each) and six paths of about 100 pixels.
        assert!(track > 6 * 120, "{track} pixels of the track's colour");
        // As frames: one picture per column, the rows one above the other.
        let frames = frames(&rows);
        assert_eq!(frames.len(), 3);
        for frame in &frames {
            assert_eq!(frame.dimensions(), sheet_size(2, 1));
        }
        // Each frame's panels are the sheet's own column, drawn at the same scale: the
        // cube's pixels in the first frame's top panel are where the sheet has them.
        let (left, top) = panel_origin(0, 1);
        let same = (0..PANEL_PX)
            .flat_map(|y| (0..PANEL_PX).map(move |x| (x, y)))
            .filter(|&(x, y)| {
                frames[1].get_pixel(x, y + TITLE_PX) == image.get_pixel(left + x, top + y)
            })
            .count();
        assert!(same > 95 * (PANEL_PX * PANEL_PX) as usize / 100, "{same}");
    }
}
