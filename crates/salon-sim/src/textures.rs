//! Terrain textures cut from real photographs.
//!
//! Each patch is a rectangle of one of the real off-road images in `data/real/images` (see
//! `assets/textures/README.md` for their sources and licences), averaged down by an integer
//! factor and stored as a PNG in `assets/textures`, compiled into the binary so that a fresh
//! clone renders the same world without the data folder. [`PATCHES`] says where each patch comes
//! from; `cargo run -p salon-sim --example make_textures -- DATA_DIR` cuts them again, and a test
//! checks that the committed files are exactly what the sources give.

use crate::error::{config_error, Result};
use salon_core::image::RgbImage;
use std::sync::OnceLock;

/// Where a patch comes from: a rectangle of a source image (pixels, top-left origin), averaged
/// over `downsample` × `downsample` blocks; and the committed PNG cut from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PatchSource {
    pub name: &'static str,
    /// Path of the source image under the real-data folder.
    pub source: &'static str,
    pub x: usize,
    pub y: usize,
    pub width: usize,
    pub height: usize,
    pub downsample: usize,
    /// `assets/textures/NAME.png`, compiled in.
    pub file: &'static [u8],
}

const FOREST_CLEAN: &str = "images/wild_visual_navigation/forest_clean.png";
const FOREST_GRASS: &str = "images/wild_visual_navigation/forest_grass.png";
const BIKE_TRAIL: &str = "images/wild_visual_navigation/mountain_bike_trail_raw.png";
const STONE_PATH: &str = "images/wild_visual_navigation/mpi_outdoor_raw.png";

/// A square patch: its name (also its file's), source image, top-left corner, side and
/// downsampling.
macro_rules! patch {
    ($name:literal, $source:expr, $x:expr, $y:expr, $side:expr, $downsample:expr) => {
        PatchSource {
            name: $name,
            source: $source,
            x: $x,
            y: $y,
            width: $side,
            height: $side,
            downsample: $downsample,
            file: include_bytes!(concat!("../assets/textures/", $name, ".png")),
        }
    };
}

/// Every patch of the bank. Only sources under a licence that allows redistribution are cut
/// (the WVN images, MIT); the Freiburg and KITTI images are not (see the README).
pub const PATCHES: [PatchSource; 18] = [
    // Forest floor: needles, leaves and bare soil between the trees.
    patch!("forest_floor_a", FOREST_CLEAN, 700, 820, 240, 3),
    patch!("forest_floor_b", FOREST_CLEAN, 1150, 830, 240, 3),
    patch!("forest_floor_c", FOREST_CLEAN, 1000, 960, 120, 3),
    // Ground cover of ivy and low grass.
    patch!("ground_cover_a", FOREST_GRASS, 700, 800, 240, 3),
    patch!("ground_cover_b", FOREST_GRASS, 1050, 760, 240, 3),
    patch!("ground_cover_c", FOREST_GRASS, 380, 660, 192, 3),
    // Undergrowth: young trees and shrubs behind the clearing.
    patch!("undergrowth_a", BIKE_TRAIL, 5, 100, 64, 1),
    patch!("undergrowth_b", FOREST_GRASS, 100, 520, 120, 1),
    patch!("undergrowth_c", FOREST_GRASS, 700, 560, 96, 1),
    // The gravel of a mountain-bike trail, in sun and in shade.
    patch!("gravel_a", BIKE_TRAIL, 150, 150, 64, 1),
    patch!("gravel_b", BIKE_TRAIL, 220, 155, 64, 1),
    patch!("gravel_c", BIKE_TRAIL, 90, 170, 48, 1),
    // Stone slabs of a park path, and the grass beside it.
    patch!("stone_a", STONE_PATH, 120, 150, 64, 1),
    patch!("stone_b", STONE_PATH, 200, 170, 48, 1),
    patch!("park_grass_a", STONE_PATH, 235, 120, 56, 1),
    // Bark of a cut trunk, and foliage.
    patch!("bark_a", FOREST_CLEAN, 280, 650, 40, 1),
    patch!("foliage_a", FOREST_CLEAN, 280, 260, 96, 1),
    // The sawn top of a stump: bare wood.
    patch!("wood_a", FOREST_CLEAN, 930, 730, 48, 1),
];

/// An RGB patch, linear in [0, 1] per channel (the photographs' sRGB values taken as they are:
/// the renderer writes albedo times light straight back to bytes).
#[derive(Debug, Clone, PartialEq)]
pub struct Patch {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<[f32; 3]>,
}

impl Patch {
    /// The colour at patch pixel (u, v), wrapping around both ways.
    pub fn at(&self, u: i64, v: i64) -> [f32; 3] {
        let (w, h) = (self.width as i64, self.height as i64);
        self.rgb[(v.rem_euclid(h) * w + u.rem_euclid(w)) as usize]
    }

    /// Mean colour of the patch.
    pub fn mean(&self) -> [f32; 3] {
        let mut sum = [0.0f64; 3];
        for p in &self.rgb {
            for c in 0..3 {
                sum[c] += p[c] as f64;
            }
        }
        sum.map(|s| (s / self.rgb.len().max(1) as f64) as f32)
    }
}

/// Decodes an 8-bit RGB or RGBA PNG (the patches and their sources). `what` names it in errors.
/// (salon-io's reader sits on salon-sim's own floor, so the simulator keeps this small one.)
pub fn decode_png(bytes: &[u8], what: &str) -> Result<RgbImage> {
    let err = |reason: String| config_error(what, reason);
    let mut decoder = png::Decoder::new(bytes);
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().map_err(|e| err(e.to_string()))?;
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).map_err(|e| err(e.to_string()))?;
    let channels = match info.color_type {
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        other => return Err(err(format!("colour type {other:?}, expected RGB or RGBA"))),
    };
    let rgb = buf[..info.buffer_size()].chunks_exact(channels).flat_map(|p| [p[0], p[1], p[2]]).collect();
    Ok(RgbImage { width: info.width as usize, height: info.height as usize, rgb })
}

/// Cuts a patch out of a decoded source image: the rectangle, averaged over blocks of
/// `downsample`², rounded to the nearest byte.
pub fn cut(source: &PatchSource, image: &RgbImage) -> Result<RgbImage> {
    let field = format!("texture `{}`", source.name);
    if source.downsample == 0
        || !source.width.is_multiple_of(source.downsample)
        || !source.height.is_multiple_of(source.downsample)
    {
        return Err(config_error(&field, "the rectangle's sides must be multiples of the downsampling"));
    }
    let (width, height) = (image.width, image.height);
    if source.x + source.width > width || source.y + source.height > height {
        return Err(config_error(&field, format!("the rectangle leaves the {width} × {height} source image")));
    }
    let d = source.downsample;
    let (w, h) = (source.width / d, source.height / d);
    let mut out = Vec::with_capacity(w * h * 3);
    for v in 0..h {
        for u in 0..w {
            for c in 0..3 {
                let mut sum = 0u32;
                for dy in 0..d {
                    for dx in 0..d {
                        let (x, y) = (source.x + u * d + dx, source.y + v * d + dy);
                        sum += image.rgb[(y * width + x) * 3 + c] as u32;
                    }
                }
                let n = (d * d) as u32;
                out.push(((sum + n / 2) / n) as u8);
            }
        }
    }
    Ok(RgbImage { width: w, height: h, rgb: out })
}

/// The compiled-in patches, decoded once (an error if a committed file does not decode: a
/// broken checkout, which the tests catch).
fn bank() -> Result<&'static [Patch]> {
    static BANK: OnceLock<Result<Vec<Patch>>> = OnceLock::new();
    let bank = BANK.get_or_init(|| {
        PATCHES
            .iter()
            .map(|source| {
                let image = decode_png(source.file, &format!("texture `{}`", source.name))?;
                let rgb = image.rgb.chunks_exact(3).map(|p| [0, 1, 2].map(|c| p[c] as f32 / 255.0)).collect();
                Ok(Patch { width: image.width, height: image.height, rgb })
            })
            .collect()
    });
    bank.as_deref().map_err(Clone::clone)
}

/// The patch called `name`.
pub fn patch_named(name: &str) -> Result<&'static Patch> {
    let Some(index) = PATCHES.iter().position(|p| p.name == name) else {
        let known: Vec<&str> = PATCHES.iter().map(|p| p.name).collect();
        return Err(config_error("texture", format!("unknown texture patch `{name}` (known: {})", known.join(", "))));
    };
    Ok(&bank()?[index])
}
