//! Terrain textures cut from real photographs.
//!
//! Each patch is a rectangle of one of the real off-road images in `data/real/images` (see
//! `assets/textures/README.md` for their sources and licences), averaged down by an integer
//! factor and stored as a PNG in `assets/textures`, compiled into the binary so that a fresh
//! clone renders the same world without the data folder. [`PATCHES`] says where each patch comes
//! from; `cargo run -p salon-sim --example make_textures -- DATA_DIR` cuts them again, and a test
//! checks that the committed files are exactly what the sources give.

use crate::error::{config_error, Result};
use std::sync::OnceLock;

/// Where a patch comes from: a rectangle of a source image (pixels, top-left origin), averaged
/// over `downsample` × `downsample` blocks.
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
}

const FOREST_CLEAN: &str = "images/wild_visual_navigation/forest_clean.png";
const FOREST_GRASS: &str = "images/wild_visual_navigation/forest_grass.png";
const BIKE_TRAIL: &str = "images/wild_visual_navigation/mountain_bike_trail_raw.png";
const STONE_PATH: &str = "images/wild_visual_navigation/mpi_outdoor_raw.png";

const fn patch(
    name: &'static str,
    source: &'static str,
    x: usize,
    y: usize,
    side: usize,
    downsample: usize,
) -> PatchSource {
    PatchSource { name, source, x, y, width: side, height: side, downsample }
}

/// Every patch of the bank. Only sources under a licence that allows redistribution are cut
/// (the WVN images, MIT); the Freiburg and KITTI images are not (see the README).
pub const PATCHES: [PatchSource; 18] = [
    // Forest floor: needles, leaves and bare soil between the trees.
    patch("forest_floor_a", FOREST_CLEAN, 700, 820, 240, 3),
    patch("forest_floor_b", FOREST_CLEAN, 1150, 830, 240, 3),
    patch("forest_floor_c", FOREST_CLEAN, 1000, 960, 120, 3),
    // Ground cover of ivy and low grass.
    patch("ground_cover_a", FOREST_GRASS, 700, 800, 240, 3),
    patch("ground_cover_b", FOREST_GRASS, 1050, 760, 240, 3),
    patch("ground_cover_c", FOREST_GRASS, 380, 660, 192, 3),
    // Undergrowth: young trees and shrubs behind the clearing.
    patch("undergrowth_a", BIKE_TRAIL, 5, 100, 64, 1),
    patch("undergrowth_b", FOREST_GRASS, 100, 520, 120, 1),
    patch("undergrowth_c", FOREST_GRASS, 700, 560, 96, 1),
    // The gravel of a mountain-bike trail, in sun and in shade.
    patch("gravel_a", BIKE_TRAIL, 150, 150, 64, 1),
    patch("gravel_b", BIKE_TRAIL, 220, 155, 64, 1),
    patch("gravel_c", BIKE_TRAIL, 90, 170, 48, 1),
    // Stone slabs of a park path, and the grass beside it.
    patch("stone_a", STONE_PATH, 120, 150, 64, 1),
    patch("stone_b", STONE_PATH, 200, 170, 48, 1),
    patch("park_grass_a", STONE_PATH, 235, 120, 56, 1),
    // Bark of a conifer trunk, and foliage.
    patch("bark_a", FOREST_CLEAN, 280, 650, 40, 1),
    patch("foliage_a", FOREST_CLEAN, 280, 260, 96, 1),
    // The sawn top of a stump: bare wood.
    patch("wood_a", FOREST_CLEAN, 930, 730, 48, 1),
];

/// The committed patch files, in the order of [`PATCHES`].
const FILES: [&[u8]; 18] = [
    include_bytes!("../assets/textures/forest_floor_a.png"),
    include_bytes!("../assets/textures/forest_floor_b.png"),
    include_bytes!("../assets/textures/forest_floor_c.png"),
    include_bytes!("../assets/textures/ground_cover_a.png"),
    include_bytes!("../assets/textures/ground_cover_b.png"),
    include_bytes!("../assets/textures/ground_cover_c.png"),
    include_bytes!("../assets/textures/undergrowth_a.png"),
    include_bytes!("../assets/textures/undergrowth_b.png"),
    include_bytes!("../assets/textures/undergrowth_c.png"),
    include_bytes!("../assets/textures/gravel_a.png"),
    include_bytes!("../assets/textures/gravel_b.png"),
    include_bytes!("../assets/textures/gravel_c.png"),
    include_bytes!("../assets/textures/stone_a.png"),
    include_bytes!("../assets/textures/stone_b.png"),
    include_bytes!("../assets/textures/park_grass_a.png"),
    include_bytes!("../assets/textures/bark_a.png"),
    include_bytes!("../assets/textures/foliage_a.png"),
    include_bytes!("../assets/textures/wood_a.png"),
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

/// Decodes an 8-bit RGB or RGBA PNG to rows of bytes (RGB). `what` names it in errors.
pub fn decode_rgb_png(bytes: &[u8], what: &str) -> Result<(usize, usize, Vec<u8>)> {
    let err = |reason: String| config_error(what, reason);
    let mut decoder = png::Decoder::new(bytes);
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().map_err(|e| err(e.to_string()))?;
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).map_err(|e| err(e.to_string()))?;
    let (w, h) = (info.width as usize, info.height as usize);
    let channels = match info.color_type {
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        other => return Err(err(format!("colour type {other:?}, expected RGB or RGBA"))),
    };
    let data = &buf[..info.buffer_size()];
    let rgb = data.chunks_exact(channels).flat_map(|p| [p[0], p[1], p[2]]).collect();
    Ok((w, h, rgb))
}

/// Cuts a patch out of a decoded source image (`width` × `height` RGB bytes): the rectangle,
/// averaged over blocks of `downsample`², rounded to the nearest byte.
pub fn cut(source: &PatchSource, width: usize, height: usize, rgb: &[u8]) -> Result<(usize, usize, Vec<u8>)> {
    let field = format!("texture `{}`", source.name);
    if source.downsample == 0
        || !source.width.is_multiple_of(source.downsample)
        || !source.height.is_multiple_of(source.downsample)
    {
        return Err(config_error(&field, "the rectangle's sides must be multiples of the downsampling"));
    }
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
                        sum += rgb[(y * width + x) * 3 + c] as u32;
                    }
                }
                let n = (d * d) as u32;
                out.push(((sum + n / 2) / n) as u8);
            }
        }
    }
    Ok((w, h, out))
}

/// The committed PNG of a patch, by index into [`PATCHES`].
pub fn committed_file(index: usize) -> &'static [u8] {
    FILES[index]
}

fn bank() -> &'static [Patch] {
    static BANK: OnceLock<Vec<Patch>> = OnceLock::new();
    BANK.get_or_init(|| {
        PATCHES
            .iter()
            .zip(FILES)
            .map(|(source, bytes)| {
                // The files are compiled in and checked by the tests: a failure here is a broken build.
                let (width, height, rgb) =
                    decode_rgb_png(bytes, source.name).expect("the compiled-in texture patches decode");
                let rgb = rgb.chunks_exact(3).map(|p| [0, 1, 2].map(|c| p[c] as f32 / 255.0)).collect();
                Patch { width, height, rgb }
            })
            .collect()
    })
}

/// The patch called `name`.
pub fn patch_named(name: &str) -> Result<&'static Patch> {
    PATCHES.iter().position(|p| p.name == name).map(|i| &bank()[i]).ok_or_else(|| {
        let known: Vec<&str> = PATCHES.iter().map(|p| p.name).collect();
        config_error("texture", format!("unknown texture patch `{name}` (known: {})", known.join(", ")))
    })
}
