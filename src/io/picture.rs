//! Minimal raster drawing for QC pictures (PNG via the `image` crate): panels with a frame,
//! polylines and markers in data coordinates. No text: values a person needs are in the JSON
//! written beside each picture.

use image::{Rgb, RgbImage};

pub const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
pub const GREY: Rgb<u8> = Rgb([170, 170, 170]);
pub const BLACK: Rgb<u8> = Rgb([0, 0, 0]);
pub const BLUE: Rgb<u8> = Rgb([31, 119, 180]);
pub const RED: Rgb<u8> = Rgb([214, 39, 40]);
pub const ORANGE: Rgb<u8> = Rgb([255, 127, 14]);

/// A rectangle of the image mapped to a data range.
pub struct Panel {
    pub left: u32,
    pub top: u32,
    pub width: u32,
    pub height: u32,
    pub x_range: (f64, f64),
    pub y_range: (f64, f64),
}

impl Panel {
    /// A panel whose data range covers `points` with a 5 % margin; `equal` keeps one scale.
    pub fn fit(
        left: u32,
        top: u32,
        width: u32,
        height: u32,
        points: impl Iterator<Item = (f64, f64)>,
        equal: bool,
    ) -> Self {
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for (x, y) in points {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        let (mut dx, mut dy) = ((x1 - x0).max(1e-9), (y1 - y0).max(1e-9));
        if equal {
            let per_px = (dx / f64::from(width)).max(dy / f64::from(height));
            let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
            dx = per_px * f64::from(width);
            dy = per_px * f64::from(height);
            (x0, x1, y0, y1) = (cx - dx / 2.0, cx + dx / 2.0, cy - dy / 2.0, cy + dy / 2.0);
        }
        let (mx, my) = (0.05 * dx, 0.05 * dy);
        Self {
            left,
            top,
            width,
            height,
            x_range: (x0 - mx, x1 + mx),
            y_range: (y0 - my, y1 + my),
        }
    }

    fn to_pixel(&self, x: f64, y: f64) -> (f64, f64) {
        let u = (x - self.x_range.0) / (self.x_range.1 - self.x_range.0);
        let v = (y - self.y_range.0) / (self.y_range.1 - self.y_range.0);
        (
            f64::from(self.left) + u * f64::from(self.width),
            f64::from(self.top) + (1.0 - v) * f64::from(self.height),
        )
    }

    /// The panel's border.
    pub fn frame(&self, image: &mut RgbImage) {
        let (l, t, r, b) = (
            self.left,
            self.top,
            self.left + self.width,
            self.top + self.height,
        );
        for x in l..=r {
            put(image, x as i64, t as i64, GREY);
            put(image, x as i64, b as i64, GREY);
        }
        for y in t..=b {
            put(image, l as i64, y as i64, GREY);
            put(image, r as i64, y as i64, GREY);
        }
    }

    /// A polyline through data points.
    pub fn line(&self, image: &mut RgbImage, points: &[(f64, f64)], colour: Rgb<u8>) {
        for w in points.windows(2) {
            let (a, b) = (self.to_pixel(w[0].0, w[0].1), self.to_pixel(w[1].0, w[1].1));
            let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
            for s in 0..=steps {
                let t = s as f64 / steps as f64;
                put(
                    image,
                    (a.0 + (b.0 - a.0) * t).round() as i64,
                    (a.1 + (b.1 - a.1) * t).round() as i64,
                    colour,
                );
            }
        }
    }

    /// A filled triangle through three data points.
    pub fn triangle(
        &self,
        image: &mut RgbImage,
        a: (f64, f64),
        b: (f64, f64),
        c: (f64, f64),
        colour: Rgb<u8>,
    ) {
        let (pa, pb, pc) = (
            self.to_pixel(a.0, a.1),
            self.to_pixel(b.0, b.1),
            self.to_pixel(c.0, c.1),
        );
        let edge = |p: (f64, f64), q: (f64, f64), x: f64, y: f64| {
            (q.0 - p.0) * (y - p.1) - (q.1 - p.1) * (x - p.0)
        };
        let area = edge(pa, pb, pc.0, pc.1);
        if area == 0.0 {
            return;
        }
        let (x0, x1) = (
            pa.0.min(pb.0).min(pc.0).floor() as i64,
            pa.0.max(pb.0).max(pc.0).ceil() as i64,
        );
        let (y0, y1) = (
            pa.1.min(pb.1).min(pc.1).floor() as i64,
            pa.1.max(pb.1).max(pc.1).ceil() as i64,
        );
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (fx, fy) = (x as f64, y as f64);
                let (w0, w1, w2) = (
                    edge(pb, pc, fx, fy) / area,
                    edge(pc, pa, fx, fy) / area,
                    edge(pa, pb, fx, fy) / area,
                );
                if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                    put(image, x, y, colour);
                }
            }
        }
    }

    /// A filled square marker of half-size `r` pixels.
    pub fn marker(&self, image: &mut RgbImage, x: f64, y: f64, r: i64, colour: Rgb<u8>) {
        let (px, py) = self.to_pixel(x, y);
        for dy in -r..=r {
            for dx in -r..=r {
                put(
                    image,
                    px.round() as i64 + dx,
                    py.round() as i64 + dy,
                    colour,
                );
            }
        }
    }
}

fn put(image: &mut RgbImage, x: i64, y: i64, colour: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < image.width() && (y as u32) < image.height() {
        image.put_pixel(x as u32, y as u32, colour);
    }
}

/// Encode `image` as PNG bytes.
/// An endlessly looping GIF of `frames` (all of one size), `delay_ms` each; colours reduced
/// to 256 per frame (NeuQuant, deterministic).
pub fn gif(frames: &[RgbImage], delay_ms: u32) -> Vec<u8> {
    use image::codecs::gif::{GifEncoder, Repeat};
    let mut bytes = Vec::new();
    {
        let mut encoder = GifEncoder::new_with_speed(&mut bytes, 30);
        encoder
            .set_repeat(Repeat::Infinite)
            .expect("GIF encoding to memory");
        for frame in frames {
            let rgba = image::DynamicImage::ImageRgb8(frame.clone()).into_rgba8();
            let delay = image::Delay::from_numer_denom_ms(delay_ms, 1);
            encoder
                .encode_frame(image::Frame::from_parts(rgba, 0, 0, delay))
                .expect("GIF encoding to memory");
        }
    }
    bytes
}

pub fn png(image: &RgbImage) -> Vec<u8> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    image
        .write_to(&mut bytes, image::ImageFormat::Png)
        .expect("PNG encoding to memory");
    bytes.into_inner()
}
