//! Animations: pictures side by side, frame after frame, written as a looping GIF (the `gif`
//! crate) on a fixed palette, so that the same frames always give the same file.

use super::Canvas;
use anyhow::{ensure, Context, Result};
use std::borrow::Cow;
use std::path::Path;

/// Levels per channel of the fixed palette: 6 × 7 × 6 = 252 colours (green, which the eye
/// resolves best, gets the seventh level).
const LEVELS: [usize; 3] = [6, 7, 6];

/// The palette index nearest to an RGB colour, channel by channel.
fn palette_index(rgb: &[u8]) -> u8 {
    let level = |v: u8, n: usize| ((v as usize * (n - 1) + 127) / 255).min(n - 1);
    let (r, g, b) = (level(rgb[0], LEVELS[0]), level(rgb[1], LEVELS[1]), level(rgb[2], LEVELS[2]));
    ((r * LEVELS[1] + g) * LEVELS[2] + b) as u8
}

/// The palette: index `(r * 7 + g) * 6 + b` is levels r, g, b spread over 0–255; 256 entries,
/// the last four unused (black).
fn palette() -> Vec<u8> {
    let mut p = vec![0u8; 256 * 3];
    let value = |l: usize, n: usize| ((l * 255 + (n - 1) / 2) / (n - 1)) as u8;
    for r in 0..LEVELS[0] {
        for g in 0..LEVELS[1] {
            for b in 0..LEVELS[2] {
                let i = ((r * LEVELS[1] + g) * LEVELS[2] + b) * 3;
                p[i..i + 3].copy_from_slice(&[value(r, LEVELS[0]), value(g, LEVELS[1]), value(b, LEVELS[2])]);
            }
        }
    }
    p
}

/// The light background of [`side_by_side`].
pub const SHEET: [u8; 3] = [245, 245, 245];

/// Pictures (RGB, row-major) side by side on a light background ([`SHEET`]), tops aligned,
/// `gap` pixels apart.
pub fn side_by_side(pictures: &[&Canvas], gap: usize) -> Canvas {
    let width = pictures.iter().map(|p| p.width).sum::<usize>() + gap * (pictures.len() + 1);
    let height = pictures.iter().map(|p| p.height).max().unwrap_or(0) + 2 * gap;
    let mut out = Canvas::new(width, height);
    out.fill_rect(0, 0, width as i64, height as i64, SHEET);
    let mut x0 = gap;
    for p in pictures {
        for y in 0..p.height {
            let from = y * p.width * 3;
            let to = ((y + gap) * width + x0) * 3;
            out.rgb[to..to + p.width * 3].copy_from_slice(&p.rgb[from..from + p.width * 3]);
        }
        x0 += p.width + gap;
    }
    out
}

/// `frames` on canvases of the largest frame's size, each at the top left on `background`:
/// figures whose titles or legends differ in width (a map of many small cells is narrower than
/// its title) become frames of one size, as a GIF needs.
pub fn padded_to_largest(frames: Vec<Canvas>, background: [u8; 3]) -> Vec<Canvas> {
    let width = frames.iter().map(|f| f.width).max().unwrap_or(0);
    let height = frames.iter().map(|f| f.height).max().unwrap_or(0);
    frames
        .into_iter()
        .map(|f| {
            if (f.width, f.height) == (width, height) {
                return f;
            }
            let mut out = Canvas::new(width, height);
            out.fill_rect(0, 0, width as i64, height as i64, background);
            for y in 0..f.height {
                out.rgb[y * width * 3..(y * width + f.width) * 3]
                    .copy_from_slice(&f.rgb[y * f.width * 3..(y + 1) * f.width * 3]);
            }
            out
        })
        .collect()
}

/// An RGB image enlarged `factor` times (each pixel a block).
pub fn enlarged(width: usize, height: usize, rgb: &[u8], factor: usize) -> Canvas {
    let mut out = Canvas::new(width * factor, height * factor);
    for y in 0..height * factor {
        for x in 0..width * factor {
            let (from, to) = (((y / factor) * width + x / factor) * 3, (y * width * factor + x) * 3);
            out.rgb[to..to + 3].copy_from_slice(&rgb[from..from + 3]);
        }
    }
    out
}

/// Writes `frames` (all one size) as a GIF that loops forever, `delay_s` per frame, atomically.
pub fn write_gif(path: &Path, frames: &[Canvas], delay_s: f64) -> Result<()> {
    let first = frames.first().context("an animation needs at least one frame")?;
    let (w, h) = (first.width, first.height);
    ensure!(frames.iter().all(|f| f.width == w && f.height == h), "the animation's frames differ in size");
    ensure!(
        w > 0 && h > 0 && w <= u16::MAX as usize && h <= u16::MAX as usize,
        "a GIF frame is 1 to 65,535 pixels a side, not {w} × {h}"
    );
    let mut file = salon_io::atomic::AtomicFile::create(path)?;
    {
        let palette = palette();
        let mut encoder = gif::Encoder::new(&mut file, w as u16, h as u16, &palette)
            .with_context(|| format!("cannot write {}", path.display()))?;
        encoder.set_repeat(gif::Repeat::Infinite)?;
        let delay = (delay_s * 100.0).round().clamp(1.0, u16::MAX as f64) as u16;
        for f in frames {
            let indices: Vec<u8> = f.rgb.chunks_exact(3).map(palette_index).collect();
            let frame = gif::Frame {
                width: w as u16,
                height: h as u16,
                delay,
                buffer: Cow::Owned(indices),
                ..Default::default()
            };
            encoder.write_frame(&frame).with_context(|| format!("cannot write {}", path.display()))?;
        }
    }
    Ok(file.commit()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_palette_holds_its_own_colours_and_the_corners() {
        let p = palette();
        for i in 0..252 {
            assert_eq!(palette_index(&p[i * 3..i * 3 + 3]) as usize, i);
        }
        assert_eq!(&p[palette_index(&[255, 255, 255]) as usize * 3..][..3], &[255, 255, 255]);
        assert_eq!(&p[palette_index(&[0, 0, 0]) as usize * 3..][..3], &[0, 0, 0]);
        // Magenta (the OOD colour) is exactly in the palette.
        assert_eq!(&p[palette_index(&[255, 0, 255]) as usize * 3..][..3], &[255, 0, 255]);
    }

    #[test]
    fn a_written_animation_decodes_to_its_frames() {
        // Two 3 × 2 frames; the gif crate's decoder reads them back through the palette.
        let mut a = Canvas::new(3, 2);
        a.fill_rect(0, 0, 3, 2, [255, 0, 255]);
        let mut b = Canvas::new(3, 2);
        b.set(1, 1, [255, 255, 255]);
        let dir = std::env::temp_dir().join(format!("salon-gif-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.gif");
        write_gif(&path, &[a, b], 0.5).unwrap();
        let mut options = gif::DecodeOptions::new();
        options.set_color_output(gif::ColorOutput::RGBA);
        let mut decoder = options.read_info(std::fs::File::open(&path).unwrap()).unwrap();
        let first = decoder.read_next_frame().unwrap().unwrap();
        assert_eq!((first.width, first.height, first.delay), (3, 2, 50));
        assert!(first.buffer.chunks(4).all(|px| px == [255, 0, 255, 255]));
        let second = decoder.read_next_frame().unwrap().unwrap().buffer.to_vec();
        assert_eq!(&second[(3 + 1) * 4..][..3], &[255, 255, 255]);
        assert_eq!(&second[..3], &[0, 0, 0]);
        assert!(decoder.read_next_frame().unwrap().is_none());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn frames_of_different_sizes_are_padded_to_the_largest() {
        let mut a = Canvas::new(2, 3);
        a.fill_rect(0, 0, 2, 3, [10, 20, 30]);
        let mut b = Canvas::new(4, 1);
        b.fill_rect(0, 0, 4, 1, [40, 50, 60]);
        let padded = padded_to_largest(vec![a.clone(), b], [1, 2, 3]);
        assert!(padded.iter().all(|f| (f.width, f.height) == (4, 3)));
        let px = |f: &Canvas, x: usize, y: usize| f.rgb[(y * f.width + x) * 3..][..3].to_vec();
        assert_eq!(px(&padded[0], 1, 2), vec![10, 20, 30]);
        assert_eq!(px(&padded[0], 2, 0), vec![1, 2, 3]);
        assert_eq!(px(&padded[1], 3, 0), vec![40, 50, 60]);
        assert_eq!(px(&padded[1], 0, 1), vec![1, 2, 3]);
        // Frames of one size pass unchanged, and so a GIF can be written from any mix.
        assert_eq!(padded_to_largest(vec![a.clone()], [0, 0, 0])[0].rgb, a.rgb);
    }

    #[test]
    fn pictures_sit_side_by_side() {
        let mut a = Canvas::new(2, 2);
        a.fill_rect(0, 0, 2, 2, [10, 10, 10]);
        let big = enlarged(2, 2, &a.rgb, 2);
        assert_eq!((big.width, big.height), (4, 4));
        let joined = side_by_side(&[&a, &big], 1);
        assert_eq!((joined.width, joined.height), (2 + 4 + 3, 4 + 2));
        let at = |x: usize, y: usize| joined.rgb[(y * joined.width + x) * 3];
        assert_eq!(at(1, 1), 10);
        assert_eq!(at(3, 1), 245);
        assert_eq!(at(4, 4), 10);
    }
}
