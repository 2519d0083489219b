//! Raster pictures as files: PNG and looping GIF encoding (the `image` crate), and the colours
//! the slice overlays draw in. Charts with axes and text are `report::plots`'.

use image::{Rgb, RgbImage};

pub const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
pub const RED: Rgb<u8> = Rgb([214, 39, 40]);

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

/// Encode `image` as PNG bytes.
pub fn png(image: &RgbImage) -> Vec<u8> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    image
        .write_to(&mut bytes, image::ImageFormat::Png)
        .expect("PNG encoding to memory");
    bytes.into_inner()
}
