//! Text set on its baseline in the bitmap pictures.
//!
//! plotters 0.3.7 (feature `ab_glyph`) places each glyph by its own top, rounded toward zero,
//! so at some sizes — 11 and 13 px, the ticks' among them — a '.' or ',' sits a pixel above
//! the digits' baseline and a tick reads "20·5". [`BaselineText`] hands every drawing call to the backend it wraps except
//! text, which it sets itself with ab_glyph: each glyph outlined at its pen position on one
//! baseline, half the font size below the top of the box plotters lays the text out in, so
//! anchors, rotations and measured sizes stay plotters' own. It draws in the one font the
//! pictures use, [`super::plots::FONT`], whatever family a style names.

use ab_glyph::{point, Font, FontRef, ScaleFont};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingErrorKind,
};

/// A backend that sets text on its baseline and passes all else to `inner`.
pub struct BaselineText<B> {
    inner: B,
    font: FontRef<'static>,
}

impl<B> BaselineText<B> {
    /// `None` if the built-in font cannot be read, which is a build defect.
    pub fn new(inner: B) -> Option<Self> {
        let font = FontRef::try_from_slice(super::plots::FONT).ok()?;
        Some(Self { inner, font })
    }
}

impl<B: DrawingBackend> DrawingBackend for BaselineText<B> {
    type ErrorType = B::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.inner.get_size()
    }

    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.present()
    }

    fn draw_pixel(
        &mut self,
        point: BackendCoord,
        color: BackendColor,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_pixel(point, color)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_path(path, style)
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.draw_circle(center, radius, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.fill_polygon(vert, style)
    }

    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.inner.blit_bitmap(pos, size, src)
    }

    fn estimate_text_size<S: BackendTextStyle>(
        &self,
        text: &str,
        style: &S,
    ) -> Result<(u32, u32), DrawingErrorKind<Self::ErrorType>> {
        self.inner.estimate_text_size(text, style)
    }

    fn draw_text<S: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        let color = style.color();
        if color.alpha == 0.0 {
            return Ok(());
        }
        let ((min_x, min_y), (max_x, max_y)) = style
            .layout_box(text)
            .map_err(|e| DrawingErrorKind::FontError(Box::new(e)))?;
        let (width, height) = (max_x - min_x, max_y - min_y);
        let anchor = style.anchor();
        let dx = match anchor.h_pos {
            HPos::Left => 0,
            HPos::Right => -width,
            HPos::Center => -width / 2,
        };
        let dy = match anchor.v_pos {
            VPos::Top => 0,
            VPos::Center => -height / 2,
            VPos::Bottom => -height,
        };
        let transform = style.transform();
        let (w, h) = self.get_size();
        let size = style.size() as f32;
        let scaled = self.font.as_scaled(size);
        let mut pen = 0.0;
        let mut previous = None;
        for c in text.chars() {
            let id = scaled.glyph_id(c);
            if let Some(previous) = previous {
                pen += scaled.kern(previous, id);
            }
            previous = Some(id);
            // Whole pixels, as plotters places glyphs: a baseline between two rows blurs them.
            let glyph = id.with_scale_and_position(size, point(pen.round(), (size / 2.0).ceil()));
            pen += scaled.h_advance(id);
            let Some(outline) = self.font.outline_glyph(glyph) else {
                continue;
            };
            let corner = outline.px_bounds().min;
            let mut drawn = Ok(());
            outline.draw(|gx, gy, coverage| {
                let (x, y) = (corner.x as i32 + gx as i32, corner.y as i32 + gy as i32);
                let (x, y) = transform.transform(x + dx - min_x, y + dy - min_y);
                let (x, y) = (pos.0 + x, pos.1 + y);
                if drawn.is_ok() && x >= 0 && y >= 0 && x < w as i32 && y < h as i32 {
                    drawn = self
                        .inner
                        .draw_pixel((x, y), color.mix(f64::from(coverage)));
                }
            });
            drawn?;
        }
        Ok(())
    }
}

/// How wide (px) `text` is set at `px` px, as [`write_onto`] sets it (measured as the plots
/// measure their text).
pub fn width_px(text: &str, px: u32) -> u32 {
    super::plots::register_font();
    let font = ("sans-serif", px).into_font().into();
    super::plots::text_size(&font, &[text]).map_or(0, |(w, _)| w.max(0) as u32)
}

/// Write each of `lines` — its text, its top-left corner (px) and its size (px) — in black
/// onto `image`.
pub fn write_onto(image: &mut image::RgbImage, lines: &[(String, (i32, i32), u32)]) {
    super::plots::register_font();
    let (w, h) = image.dimensions();
    let backend = BitMapBackend::with_buffer(image.as_mut(), (w, h));
    let root = BaselineText::new(backend)
        .expect("the built-in font loads")
        .into_drawing_area();
    for (text, at, px) in lines {
        root.draw(&Text::new(text.as_str(), *at, ("sans-serif", *px)))
            .expect("drawing into memory cannot fail");
    }
    root.present().expect("drawing into memory cannot fail");
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lowest inked row of each run of inked columns in a picture of `text` at `size` px,
    /// drawn through `BaselineText` or, if `baselined` is false, by plotters alone.
    fn lowest_rows(text: &str, size: u32, baselined: bool) -> Vec<u32> {
        super::super::plots::register_font();
        let (w, h) = (200u32, 60u32);
        let mut buffer = vec![255u8; (w * h * 3) as usize];
        {
            let backend = BitMapBackend::with_buffer(&mut buffer, (w, h));
            let text = Text::new(text, (4, 10), ("sans-serif", size));
            if baselined {
                let root = BaselineText::new(backend).unwrap().into_drawing_area();
                root.draw(&text).unwrap();
                root.present().unwrap();
            } else {
                let root = backend.into_drawing_area();
                root.draw(&text).unwrap();
                root.present().unwrap();
            }
        }
        let image = image::RgbImage::from_raw(w, h, buffer).unwrap();
        let inked = |x: u32, y: u32| image.get_pixel(x, y).0[0] < 128;
        let mut rows = vec![];
        let mut run: Option<u32> = None;
        for x in 0..w {
            let lowest = (0..h).filter(|&y| inked(x, y)).max();
            run = match (run, lowest) {
                (Some(r), Some(l)) => Some(r.max(l)),
                (None, Some(l)) => Some(l),
                (Some(r), None) => {
                    rows.push(r);
                    None
                }
                (None, None) => None,
            };
        }
        rows
    }

    /// '1' stands on a flat foot, so its lowest inked row is the baseline's.
    #[test]
    fn a_point_sits_on_the_digits_baseline() {
        for size in [11, 12, 13, 14, 18] {
            let rows = lowest_rows("1.1", size, true);
            assert!(
                rows.len() == 3 && rows[1] == rows[0] && rows[1] == rows[2],
                "{size} px: lowest inked rows of '1', '.', '1': {rows:?}"
            );
        }
        // What it mends: plotters alone lifts the point off the baseline at the ticks' 13 px.
        let lifted = lowest_rows("1.1", 13, false);
        assert!(lifted.len() == 3 && lifted[1] < lifted[0], "{lifted:?}");
    }
}
