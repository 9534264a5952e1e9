//! Procedural 2.5-D worlds: a height field, a terrain class per cell, objects,
//! and each class's appearance, surface profile and lethal flag.
//!
//! Two heights per cell: `ground_m`, what the wheels roll on, and `surface_m`,
//! what the sensors see (ground + vegetation + objects). Tall vegetation is
//! therefore an obstacle to geometry but soft to drive through; rough gravel is
//! flat to geometry but rough to drive on.

use crate::course;
use crate::error::{config_error, positive, Result};
use crate::noise;
use crate::road_profile::{IsoClass, ProfileTable};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The generator's version: bump it when [`World::generate`] makes a different world from the
/// same configuration and seed, so that whatever was trained on the old worlds (the benchmark's
/// cached rivals, `salon_eval::training_cache`) is trained again.
pub const GENERATOR_VERSION: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainClass {
    pub name: String,
    pub lethal: bool,
    /// ISO 8608 class letter of the surface profile (A smoothest … H).
    pub iso_class: String,
    /// Height the sensors see above the ground (vegetation), metres.
    #[serde(default)]
    pub visual_height_m: f64,
    /// Base colour, linear RGB in [0, 1].
    pub colour: [f64; 3],
    /// Relative brightness variation of the texture.
    pub texture_contrast: f64,
    /// Feature size of the coarsest texture octave, metres; with photo `textures`, metres per
    /// patch pixel.
    pub texture_scale_m: f64,
    /// Photo patches ([`crate::textures::PATCHES`]) the class is painted with, blended in space;
    /// empty for the procedural texture of `colour`.
    #[serde(default)]
    pub textures: Vec<String>,
    /// Colour multiplier of the photo texture: look-alike classes differ by a few per cent here.
    #[serde(default = "unit_tint")]
    pub tint: [f64; 3],
    /// Height texture the sensors see (ruts, stones, slabs), metres from trough to crest. The
    /// wheels roll on the class's surface profile, not on this.
    #[serde(default)]
    pub relief_m: f64,
}

fn unit_tint() -> [f64; 3] {
    [1.0, 1.0, 1.0]
}

/// The light the albedo is baked under: a sun (which objects and vegetation shade the ground
/// from) and the sky's ambient share. `ambient = 1` is the flat, unlit look of earlier versions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LightConfig {
    /// Sun elevation above the horizon, degrees.
    pub sun_elevation_deg: f64,
    /// Sun azimuth, degrees counter-clockwise from the world's +x axis.
    pub sun_azimuth_deg: f64,
    /// Share of the light on flat, sunlit ground that comes from the sky (what a shadow keeps).
    pub ambient: f64,
}

impl Default for LightConfig {
    fn default() -> Self {
        LightConfig { sun_elevation_deg: 40.0, sun_azimuth_deg: 135.0, ambient: 0.45 }
    }
}

/// A smooth field that scales each class's surface profile in space, so that a class is not one
/// roughness: the profile's amplitude is multiplied by `exp(variation · u)`, `u` a fractal noise in
/// [-1, 1] of feature size `scale_m` (the band power by its square).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoughnessFieldConfig {
    pub variation: f64,
    pub scale_m: f64,
}

impl Default for RoughnessFieldConfig {
    fn default() -> Self {
        RoughnessFieldConfig { variation: 0.35, scale_m: 20.0 }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectShape {
    /// A vertical cylinder (tree trunk and crown, post, rock).
    Cylinder,
    /// An axis-aligned box (car, wall, crate).
    Box,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectKind {
    /// The terrain class whose appearance and lethal flag the object takes.
    pub class: String,
    pub shape: ObjectShape,
    /// Objects per 100 m² away from the course.
    pub density_per_100m2: f64,
    /// Objects placed on the course itself (the robot must go round them).
    #[serde(default)]
    pub on_course: usize,
    pub size_m: [f64; 2],
    pub height_m: [f64; 2],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundPatch {
    pub class: String,
    /// Share of the ground away from the trail.
    pub weight: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    pub size_m: f64,
    pub resolution_m: f64,
    pub hill_amplitude_m: f64,
    pub hill_scale_m: f64,
    /// Feature size of the ground-class patches.
    pub patch_scale_m: f64,
    pub classes: Vec<TerrainClass>,
    pub ground: Vec<GroundPatch>,
    /// The class laid along the course, and its width.
    pub trail_class: String,
    pub trail_width_m: f64,
    /// Share of the course laid with trail, in `trail_segments` stretches starting at the first
    /// waypoint; the rest crosses the ground classes, so that the robot meets other terrain.
    pub trail_fraction: f64,
    pub trail_segments: usize,
    /// Objects keep this far from the course centre line (except `on_course` ones).
    pub course_clearance_m: f64,
    pub objects: Vec<ObjectKind>,
    /// Loop radius of the figure-8 course.
    pub course_radius_m: f64,
    /// Albedo texture resolution (metres per texel).
    pub texture_resolution_m: f64,
    #[serde(default)]
    pub light: LightConfig,
    #[serde(default)]
    pub roughness_field: RoughnessFieldConfig,
    /// Pairs of classes meant to look alike while driving differently (checked by `salon bench
    /// appearance`: a colour-only classifier must confuse them).
    #[serde(default)]
    pub look_alikes: Vec<[String; 2]>,
}

fn class(
    name: &str,
    lethal: bool,
    iso: &str,
    visual_height_m: f64,
    colour: [f64; 3],
    contrast: f64,
    scale: f64,
) -> TerrainClass {
    TerrainClass {
        name: name.into(),
        lethal,
        iso_class: iso.into(),
        visual_height_m,
        colour,
        texture_contrast: contrast,
        texture_scale_m: scale,
        textures: vec![],
        tint: unit_tint(),
        relief_m: 0.0,
    }
}

/// A class painted with photo patches (at the class's `texture_scale_m` metres per patch pixel),
/// a colour multiplier, and the height relief the sensors see. `colour` is the patches' look, for
/// legends.
fn photo(base: TerrainClass, patches: &[&str], tint: [f64; 3], relief_m: f64) -> TerrainClass {
    TerrainClass { textures: patches.iter().map(|p| p.to_string()).collect(), tint, relief_m, ..base }
}

fn patch(class: &str, weight: f64) -> GroundPatch {
    GroundPatch { class: class.into(), weight }
}

fn objects(
    class: &str,
    shape: ObjectShape,
    density: f64,
    on_course: usize,
    size: [f64; 2],
    height: [f64; 2],
) -> ObjectKind {
    ObjectKind { class: class.into(), shape, density_per_100m2: density, on_course, size_m: size, height_m: height }
}

impl WorldConfig {
    /// The ATV's world: a forest trail, ground cover, undergrowth, gravel and mud; trees, rocks,
    /// and foreign objects in natural colours (logs, pallets, tarps). Ground classes are painted
    /// with patches of real photographs. Two look-alike pairs drive differently: short against
    /// rutted grass (the same ground cover, a shade darker, with ruts the lidar sees) and packed
    /// against rough gravel (the same stones, a little denser): only driving tells them apart.
    pub fn offroad() -> WorldConfig {
        let ground_cover = ["ground_cover_a", "ground_cover_b", "ground_cover_c"];
        let gravel = ["gravel_a", "gravel_b", "gravel_c"];
        let floor = ["forest_floor_a", "forest_floor_b", "forest_floor_c"];
        WorldConfig {
            size_m: 200.0,
            resolution_m: 0.25,
            hill_amplitude_m: 2.0,
            hill_scale_m: 80.0,
            patch_scale_m: 25.0,
            classes: vec![
                photo(class("trail", false, "B", 0.0, [0.45, 0.40, 0.40], 0.06, 0.06), &floor, [1.1, 1.0, 0.85], 0.0),
                photo(
                    class("short_grass", false, "C", 0.05, [0.30, 0.40, 0.34], 0.08, 0.05),
                    &ground_cover,
                    [1.0; 3],
                    0.0,
                ),
                photo(
                    class("rutted_grass", false, "E", 0.05, [0.29, 0.39, 0.33], 0.10, 0.045),
                    &ground_cover,
                    [0.96, 0.97, 0.96],
                    0.08,
                ),
                photo(
                    class("tall_vegetation", false, "C", 1.2, [0.30, 0.38, 0.22], 0.15, 0.04),
                    &["undergrowth_a", "undergrowth_b", "undergrowth_c"],
                    [0.85, 1.1, 0.75],
                    0.0,
                ),
                photo(class("packed_gravel", false, "C", 0.0, [0.30, 0.29, 0.28], 0.06, 0.04), &gravel, [1.0; 3], 0.0),
                photo(
                    class("rough_gravel", false, "F", 0.0, [0.29, 0.28, 0.28], 0.10, 0.035),
                    &gravel,
                    [0.97, 0.97, 0.98],
                    0.06,
                ),
                photo(
                    class("mud", false, "E", 0.0, [0.30, 0.25, 0.22], 0.08, 0.06),
                    &["forest_floor_b", "forest_floor_c"],
                    [0.72, 0.62, 0.55],
                    0.0,
                ),
                photo(
                    class("tree", true, "A", 0.0, [0.30, 0.28, 0.25], 0.20, 0.03),
                    &["bark_a", "foliage_a"],
                    [0.6, 0.55, 0.5],
                    0.0,
                ),
                photo(
                    class("rock", true, "A", 0.0, [0.30, 0.32, 0.34], 0.15, 0.03),
                    &["stone_a", "stone_b"],
                    [1.1; 3],
                    0.0,
                ),
                photo(
                    class("log", true, "A", 0.0, [0.55, 0.50, 0.42], 0.10, 0.03),
                    &["bark_a"],
                    [0.75, 0.65, 0.55],
                    0.0,
                ),
                photo(class("pallet", true, "A", 0.0, [0.55, 0.48, 0.40], 0.10, 0.03), &["wood_a"], [1.0; 3], 0.0),
                class("tarp", true, "A", 0.0, [0.27, 0.31, 0.21], 0.08, 0.8),
            ],
            ground: vec![
                patch("short_grass", 0.25),
                patch("rutted_grass", 0.15),
                patch("tall_vegetation", 0.2),
                patch("packed_gravel", 0.12),
                patch("rough_gravel", 0.15),
                patch("mud", 0.13),
            ],
            trail_class: "trail".into(),
            trail_width_m: 5.0,
            trail_fraction: 0.5,
            trail_segments: 4,
            course_clearance_m: 6.0,
            objects: vec![
                objects("tree", ObjectShape::Cylinder, 0.6, 0, [0.6, 1.4], [5.0, 10.0]),
                objects("rock", ObjectShape::Cylinder, 0.2, 0, [0.6, 1.6], [0.6, 1.4]),
                objects("log", ObjectShape::Box, 0.01, 1, [0.5, 3.0], [0.4, 0.7]),
                objects("pallet", ObjectShape::Box, 0.005, 1, [1.0, 1.4], [0.3, 0.6]),
                objects("tarp", ObjectShape::Box, 0.005, 0, [1.5, 3.0], [0.3, 0.8]),
            ],
            course_radius_m: 35.0,
            texture_resolution_m: 0.1,
            light: LightConfig::default(),
            roughness_field: RoughnessFieldConfig::default(),
            look_alikes: vec![
                ["short_grass".into(), "rutted_grass".into()],
                ["packed_gravel".into(), "rough_gravel".into()],
            ],
        }
    }

    /// The wheelchair's world: sidewalk, cobblestone, grass; cars and walls.
    pub fn urban() -> WorldConfig {
        WorldConfig {
            hill_amplitude_m: 0.3,
            patch_scale_m: 15.0,
            classes: vec![
                photo(class("sidewalk", false, "A", 0.0, [0.40, 0.42, 0.45], 0.05, 0.04), &["stone_a"], [1.25; 3], 0.0),
                photo(
                    class("cobblestone", false, "D", 0.0, [0.30, 0.31, 0.33], 0.10, 0.015),
                    &["stone_a", "stone_b"],
                    [1.0; 3],
                    0.03,
                ),
                photo(
                    class("grass", false, "C", 0.05, [0.20, 0.24, 0.22], 0.10, 0.05),
                    &["park_grass_a"],
                    [1.1; 3],
                    0.0,
                ),
                class("car", true, "A", 0.0, [0.15, 0.20, 0.60], 0.10, 2.0),
                class("wall", true, "A", 0.0, [0.70, 0.55, 0.45], 0.15, 0.5),
                class("bin", true, "A", 0.0, [0.18, 0.28, 0.22], 0.05, 1.0),
            ],
            ground: vec![patch("cobblestone", 0.4), patch("grass", 0.6)],
            trail_class: "sidewalk".into(),
            trail_width_m: 3.0,
            trail_fraction: 0.6,
            course_clearance_m: 4.0,
            objects: vec![
                objects("car", ObjectShape::Box, 0.1, 0, [1.8, 4.5], [1.4, 1.6]),
                objects("wall", ObjectShape::Box, 0.05, 0, [0.3, 8.0], [1.5, 2.5]),
                objects("bin", ObjectShape::Box, 0.01, 1, [0.6, 1.0], [0.5, 1.0]),
            ],
            course_radius_m: 25.0,
            look_alikes: vec![],
            ..WorldConfig::offroad()
        }
    }

    /// The quadruped's world: pavement, grass, trees, walls.
    pub fn park() -> WorldConfig {
        WorldConfig {
            hill_amplitude_m: 1.0,
            classes: vec![
                photo(
                    class("pavement", false, "A", 0.0, [0.36, 0.38, 0.40], 0.05, 0.04),
                    &["stone_a", "stone_b"],
                    [1.15; 3],
                    0.0,
                ),
                photo(
                    class("grass", false, "C", 0.08, [0.28, 0.38, 0.30], 0.10, 0.05),
                    &["park_grass_a", "ground_cover_a"],
                    [1.0; 3],
                    0.0,
                ),
                photo(
                    class("tree", true, "A", 0.0, [0.30, 0.28, 0.25], 0.20, 0.03),
                    &["bark_a", "foliage_a"],
                    [0.6, 0.55, 0.5],
                    0.0,
                ),
                class("wall", true, "A", 0.0, [0.65, 0.50, 0.40], 0.15, 0.5),
            ],
            ground: vec![patch("grass", 1.0)],
            trail_class: "pavement".into(),
            trail_width_m: 3.0,
            trail_fraction: 0.6,
            course_clearance_m: 4.0,
            objects: vec![
                objects("tree", ObjectShape::Cylinder, 0.4, 0, [0.6, 1.2], [5.0, 9.0]),
                objects("wall", ObjectShape::Box, 0.03, 0, [0.3, 6.0], [1.5, 2.0]),
            ],
            course_radius_m: 25.0,
            look_alikes: vec![],
            ..WorldConfig::offroad()
        }
    }

    pub fn preset(name: &str) -> Result<WorldConfig> {
        match name {
            "offroad" => Ok(WorldConfig::offroad()),
            "urban" => Ok(WorldConfig::urban()),
            "park" => Ok(WorldConfig::park()),
            other => Err(config_error("world", format!("unknown preset `{other}` (known: offroad, urban, park)"))),
        }
    }

    pub fn class_index(&self, name: &str) -> Option<usize> {
        self.classes.iter().position(|c| c.name == name)
    }

    fn class_of(&self, field: &str, name: &str) -> Result<usize> {
        self.class_index(name).ok_or_else(|| config_error(field, format!("unknown class `{name}`")))
    }

    pub fn validate(&self) -> Result<()> {
        positive("world.size_m", self.size_m)?;
        positive("world.resolution_m", self.resolution_m)?;
        positive("world.hill_scale_m", self.hill_scale_m)?;
        positive("world.patch_scale_m", self.patch_scale_m)?;
        positive("world.texture_resolution_m", self.texture_resolution_m)?;
        positive("world.course_radius_m", self.course_radius_m)?;
        if self.size_m / self.resolution_m > 8192.0 || self.size_m / self.texture_resolution_m > 8192.0 {
            return Err(config_error("world.resolution_m", "more than 8192 cells a side"));
        }
        if !(self.hill_amplitude_m >= 0.0) || !(self.trail_width_m >= 0.0) || !(self.course_clearance_m >= 0.0) {
            return Err(config_error("world", "hill_amplitude_m, trail_width_m and course_clearance_m must be ≥ 0"));
        }
        if !(0.0..=1.0).contains(&self.trail_fraction) {
            return Err(config_error("world.trail_fraction", "must lie in [0, 1]"));
        }
        if self.trail_segments == 0 {
            return Err(config_error("world.trail_segments", "must be at least 1"));
        }
        if 4.0 * self.course_radius_m + 2.0 * self.course_clearance_m > self.size_m {
            return Err(config_error("world.course_radius_m", "the figure-8 does not fit in the world"));
        }
        if self.classes.is_empty() {
            return Err(config_error("world.classes", "at least one class is needed"));
        }
        for (i, c) in self.classes.iter().enumerate() {
            if IsoClass::from_letter(&c.iso_class).is_none() {
                return Err(config_error(
                    &format!("world.classes[{i}].iso_class"),
                    format!("`{}` is not an ISO 8608 class A–H", c.iso_class),
                ));
            }
            positive(&format!("world.classes[{i}].texture_scale_m"), c.texture_scale_m)?;
            if c.colour.iter().any(|v| !(0.0..=1.0).contains(v)) {
                return Err(config_error(&format!("world.classes[{i}].colour"), "components must lie in [0, 1]"));
            }
            if !(c.visual_height_m >= 0.0) {
                return Err(config_error(&format!("world.classes[{i}].visual_height_m"), "must be ≥ 0"));
            }
            if !(c.relief_m >= 0.0 && c.relief_m <= 1.0) {
                return Err(config_error(&format!("world.classes[{i}].relief_m"), "must lie in [0, 1]"));
            }
            if c.tint.iter().any(|v| !(0.0..=4.0).contains(v)) {
                return Err(config_error(&format!("world.classes[{i}].tint"), "components must lie in [0, 4]"));
            }
            for (k, name) in c.textures.iter().enumerate() {
                crate::textures::patch_named(name)
                    .map_err(|e| config_error(&format!("world.classes[{i}].textures[{k}]"), e.to_string()))?;
            }
        }
        let light = &self.light;
        if !(light.sun_elevation_deg > 1.0 && light.sun_elevation_deg <= 90.0) {
            return Err(config_error("world.light.sun_elevation_deg", "must lie in (1, 90]"));
        }
        if !light.sun_azimuth_deg.is_finite() {
            return Err(config_error("world.light.sun_azimuth_deg", "must be a number"));
        }
        if !(0.0..=1.0).contains(&light.ambient) {
            return Err(config_error("world.light.ambient", "must lie in [0, 1]"));
        }
        if !(0.0..=3.0).contains(&self.roughness_field.variation) {
            return Err(config_error("world.roughness_field.variation", "must lie in [0, 3]"));
        }
        positive("world.roughness_field.scale_m", self.roughness_field.scale_m)?;
        for (i, pair) in self.look_alikes.iter().enumerate() {
            for (k, name) in pair.iter().enumerate() {
                self.class_of(&format!("world.look_alikes[{i}][{k}]"), name)?;
            }
        }
        self.class_of("world.trail_class", &self.trail_class)?;
        if self.ground.is_empty() || self.ground.iter().any(|g| !(g.weight > 0.0)) {
            return Err(config_error("world.ground", "need at least one patch, each with a positive weight"));
        }
        for (i, g) in self.ground.iter().enumerate() {
            self.class_of(&format!("world.ground[{i}].class"), &g.class)?;
        }
        for (i, o) in self.objects.iter().enumerate() {
            let f = format!("world.objects[{i}]");
            self.class_of(&format!("{f}.class"), &o.class)?;
            if !(o.density_per_100m2 >= 0.0) {
                return Err(config_error(&format!("{f}.density_per_100m2"), "must be ≥ 0"));
            }
            for (name, r) in [("size_m", o.size_m), ("height_m", o.height_m)] {
                if !(r[0] > 0.0 && r[1] >= r[0]) {
                    return Err(config_error(&format!("{f}.{name}"), format!("need 0 < min ≤ max, got {r:?}")));
                }
            }
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    pub class: usize,
    pub shape: ObjectShape,
    pub centre_m: [f64; 2],
    /// Cylinder: diameter twice; box: x and y extents.
    pub size_m: [f64; 2],
    pub height_m: f64,
}

/// A generated world. Cell (i, j) covers `[i·res, (i+1)·res) × [j·res, (j+1)·res)`.
#[derive(Debug, Clone)]
pub struct World {
    pub config: WorldConfig,
    pub seed: u64,
    pub cells: usize,
    pub ground_m: Vec<f32>,
    pub surface_m: Vec<f32>,
    pub class: Vec<u8>,
    pub objects: Vec<Object>,
    pub course: Vec<[f64; 2]>,
    /// RGB albedo at `texture_resolution_m`, u8 per channel.
    pub albedo: Vec<[u8; 3]>,
    pub texels: usize,
    /// One surface profile per class and wheel track.
    pub profiles: Vec<Vec<ProfileTable>>,
    /// Per class: this world's look of it.
    looks: Vec<Look>,
    /// Light on each cell's ground relative to flat sunlit ground (shading and cast shadows),
    /// baked into `albedo`.
    pub light: Vec<f32>,
    /// Per level of `LEVELS`: the highest surface in each block. A ray that stays above
    /// it until it leaves the block can skip the block.
    block_max: Vec<BlockLevel>,
    inv_resolution: f64,
    inv_texture_resolution: f64,
}

/// How one class looks in one world: its colour (varied per world), texture scale, and for
/// photo classes the patches with each one's offset (so that two classes or two worlds painted
/// from the same patch do not line up).
#[derive(Debug, Clone)]
struct Look {
    tint: [f64; 3],
    scale_m: f64,
    patches: Vec<(&'static crate::textures::Patch, [f64; 2])>,
}

/// The colour of a photo class at world point (x, y): its patches sampled at `metres_per_pixel`
/// (each from its own offset) and blended by a slow noise, so that neither a patch's edge nor its
/// repetition lines up across the ground.
fn photo_colour(
    patches: &[(&crate::textures::Patch, [f64; 2])],
    seed: u64,
    x: f64,
    y: f64,
    metres_per_pixel: f64,
) -> [f64; 3] {
    // Each patch-sized tile of the ground reads the patch from its own start and mirrored its
    // own way (a hash of the tile), so that no pattern of the photo repeats on a grid.
    let sample = |k: usize| {
        let (patch, offset) = patches[k];
        let (u, v) = ((x + offset[0]) / metres_per_pixel, (y + offset[1]) / metres_per_pixel);
        let (u, v) = (u.floor() as i64, v.floor() as i64);
        let (w, h) = (patch.width as i64, patch.height as i64);
        let (tu, tv) = (u.div_euclid(w), v.div_euclid(h));
        let hash = salon_core::rng::SeededRng::new(seed ^ (k as u64) << 56 ^ (tu as u64) << 28 ^ tv as u64).next_u64();
        let (mut pu, mut pv) = (u.rem_euclid(w), v.rem_euclid(h));
        if hash & 1 == 1 {
            pu = w - 1 - pu;
        }
        if hash & 2 == 2 {
            pv = h - 1 - pv;
        }
        patch.at(pu + (hash >> 8) as i64 % w, pv + (hash >> 32) as i64 % h).map(|c| c as f64)
    };
    if patches.len() == 1 {
        return sample(0);
    }
    // The fractal noise gathers near 0.5; stretched as the class patches' is, to reach every patch.
    let u = (noise::fractal(seed, x, y, 6.0, 2) - 0.5) * 2.2 + 0.5;
    let t = u.clamp(0.0, 0.999_999) * (patches.len() - 1) as f64;
    let k = t as usize;
    let f = t - k as f64;
    let f = f * f * (3.0 - 2.0 * f);
    let (a, b) = (sample(k), sample(k + 1));
    std::array::from_fn(|c| a[c] + (b[c] - a[c]) * f)
}

#[derive(Debug, Clone)]
struct BlockLevel {
    edge_m: f64,
    inv_edge: f64,
    blocks: usize,
    max: Vec<f32>,
}

/// Along one axis, the distance along a ray (direction component `d`, its reciprocal `inv_d`) from
/// coordinate `x` inside interval `index` of a grid of `edge_m` intervals to the interval's boundary;
/// infinite when the ray runs parallel to it.
pub(crate) fn boundary_distance(x: f64, d: f64, inv_d: f64, index: usize, edge_m: f64) -> f64 {
    if d > 1e-12 {
        ((index + 1) as f64 * edge_m - x) * inv_d
    } else if d < -1e-12 {
        (index as f64 * edge_m - x) * inv_d
    } else {
        f64::INFINITY
    }
}

/// Marks the cells (of a `cells` × `cells` grid of `resolution_m`) whose centres may lie within
/// `reach_m` of the closed polyline: those in each segment's bounding box widened by the reach and
/// a cell.
fn cells_near_polyline(points: &[[f64; 2]], reach_m: f64, resolution_m: f64, cells: usize) -> Vec<bool> {
    let mut near = vec![false; cells * cells];
    let index = |c: f64| ((c / resolution_m).max(0.0) as usize).min(cells.saturating_sub(1));
    for (k, a) in points.iter().enumerate() {
        let b = points[(k + 1) % points.len()];
        let widen = reach_m + resolution_m;
        let (i0, i1) = (index(a[0].min(b[0]) - widen), index(a[0].max(b[0]) + widen));
        let (j0, j1) = (index(a[1].min(b[1]) - widen), index(a[1].max(b[1]) + widen));
        for j in j0..=j1 {
            near[j * cells + i0..=j * cells + i1].fill(true);
        }
    }
    near
}

/// Cells per side of the blocks of each `block_max` level, finest first.
pub const LEVELS: [usize; 3] = [4, 16, 64];

/// Wheel tracks with independent profiles (left and right, front and back share a track).
pub const TRACKS: usize = 4;

impl World {
    pub fn generate(config: WorldConfig, seed: u64) -> Result<World> {
        config.validate()?;
        let cells = (config.size_m / config.resolution_m).round() as usize;
        let centre = [config.size_m / 2.0, config.size_m / 2.0];
        let course = course::figure_eight(centre, config.course_radius_m, 50.0);
        let dense_course = course::figure_eight(centre, config.course_radius_m, 1.0);
        let trail = config.class_index(&config.trail_class).unwrap_or(0);
        let ground_classes: Vec<(usize, f64)> =
            config.ground.iter().map(|g| (config.class_index(&g.class).unwrap_or(0), g.weight)).collect();
        let total_weight: f64 = ground_classes.iter().map(|g| g.1).sum();
        let mut ground_m = vec![0.0f32; cells * cells];
        let mut surface_m = vec![0.0f32; cells * cells];
        let mut class = vec![0u8; cells * cells];
        // Ground: hills, class patches, the trail along the course. Only cells near the course can
        // be trail, so only they need the (costly) distance to it; the rest are marked far.
        let course_length = course::closed_length(&dense_course);
        let near_course = cells_near_polyline(&dense_course, config.trail_width_m / 2.0, config.resolution_m, cells);
        let course_distance: Vec<(f32, f32)> = (0..cells * cells)
            .into_par_iter()
            .map(|idx| {
                if !near_course[idx] {
                    return (f32::INFINITY, 0.0);
                }
                let (i, j) = (idx % cells, idx / cells);
                let p = [(i as f64 + 0.5) * config.resolution_m, (j as f64 + 0.5) * config.resolution_m];
                let (d, along) = course::nearest_on_closed_of_length(&dense_course, course_length, p);
                (d as f32, along as f32)
            })
            .collect();
        for idx in 0..cells * cells {
            let (i, j) = (idx % cells, idx / cells);
            let (x, y) = ((i as f64 + 0.5) * config.resolution_m, (j as f64 + 0.5) * config.resolution_m);
            let h = config.hill_amplitude_m * 2.0 * (noise::fractal(seed, x, y, config.hill_scale_m, 4) - 0.5);
            ground_m[idx] = h as f32;
            let (distance, along) = course_distance[idx];
            let on_trail_stretch = (along as f64 * config.trail_segments as f64).fract() < config.trail_fraction;
            let c = if (distance as f64) < config.trail_width_m / 2.0 && on_trail_stretch {
                trail
            } else {
                // Rank the cell by a patch noise and pick the class whose cumulative weight covers it.
                let u = noise::fractal(seed ^ 0xA5A5, x, y, config.patch_scale_m, 3);
                let u = ((u - 0.5) * 2.2 + 0.5).clamp(0.0, 0.999_999) * total_weight;
                let mut acc = 0.0;
                let mut chosen = ground_classes[0].0;
                for &(c, w) in &ground_classes {
                    acc += w;
                    chosen = c;
                    if u < acc {
                        break;
                    }
                }
                chosen
            };
            class[idx] = c as u8;
            // Relief: a fine value noise the sensors see, crest to trough `relief_m`.
            let relief = config.classes[c].relief_m;
            let bumps = if relief > 0.0 { relief * (noise::value(seed ^ 0x0E11EF, x, y, 0.5) - 0.5) } else { 0.0 };
            surface_m[idx] = (h + config.classes[c].visual_height_m + bumps) as f32;
        }
        // Objects.
        let mut rng = salon_core::rng::SeededRng::new(seed ^ 0x00B1_EC75);
        let mut objects = vec![];
        let area_100m2 = config.size_m * config.size_m / 100.0;
        for kind in &config.objects {
            let c = config.class_index(&kind.class).unwrap_or(0);
            let place = |centre_m: [f64; 2], rng: &mut salon_core::rng::SeededRng| {
                let size = kind.size_m[0] + rng.uniform() * (kind.size_m[1] - kind.size_m[0]);
                let other = kind.size_m[0] + rng.uniform() * (kind.size_m[1] - kind.size_m[0]);
                let height_m = kind.height_m[0] + rng.uniform() * (kind.height_m[1] - kind.height_m[0]);
                let size_m = match kind.shape {
                    ObjectShape::Cylinder => [size, size],
                    ObjectShape::Box => {
                        if rng.uniform() < 0.5 {
                            [size, other]
                        } else {
                            [other, size]
                        }
                    }
                };
                Object { class: c, shape: kind.shape, centre_m, size_m, height_m }
            };
            let count = (kind.density_per_100m2 * area_100m2).round() as usize;
            let mut tries = 0;
            let mut placed = 0;
            while placed < count && tries < count * 20 {
                tries += 1;
                let p = [rng.uniform() * config.size_m, rng.uniform() * config.size_m];
                if course::distance_to_closed(&dense_course, p) < config.course_clearance_m + kind.size_m[1] {
                    continue;
                }
                objects.push(place(p, &mut rng));
                placed += 1;
            }
            for k in 0..kind.on_course {
                // Spread along the course, avoiding the crossing at the centre.
                let t = (k as f64 + 0.5 + 0.3 * rng.uniform()) / kind.on_course as f64;
                let p = dense_course
                    [((t * dense_course.len() as f64) as usize + dense_course.len() / 8) % dense_course.len()];
                objects.push(place(p, &mut rng));
            }
        }
        // Appearance: base colours and texture scales varied per world.
        let mut look = salon_core::rng::SeededRng::new(seed ^ 0x00C0_104E);
        let mut looks = vec![];
        for c in &config.classes {
            let variation = 0.9 + 0.2 * look.uniform();
            let scale_variation = 0.7 + 0.7 * look.uniform();
            let patches = c
                .textures
                .iter()
                .map(|name| {
                    let offset = [look.uniform() * 1000.0, look.uniform() * 1000.0];
                    crate::textures::patch_named(name).map(|p| (p, offset))
                })
                .collect::<Result<Vec<_>>>()?;
            let tint: [f64; 3] = if patches.is_empty() {
                std::array::from_fn(|k| (c.colour[k] * variation).clamp(0.0, 1.0))
            } else {
                // Photo classes keep their relative tint (look-alikes differ by a few per cent), so
                // the world's variation is one brightness for all channels.
                c.tint.map(|t| t * (0.95 + 0.1 * (variation - 0.9) / 0.2))
            };
            // A photo class's scale is fixed: it is a look-alike pair's other difference.
            let scale_m = if patches.is_empty() { c.texture_scale_m * scale_variation } else { c.texture_scale_m };
            looks.push(Look { tint, scale_m, patches });
        }
        let texels = (config.size_m / config.texture_resolution_m).round() as usize;
        let mut profiles = vec![];
        for (ci, c) in config.classes.iter().enumerate() {
            let gd = IsoClass::from_letter(&c.iso_class).map_or(0.0, |k| k.gd_n0());
            let mut per_track = vec![];
            for track in 0..TRACKS {
                per_track.push(ProfileTable::iso(
                    gd,
                    0.05,
                    10.0,
                    500.0,
                    0.01,
                    seed ^ ((ci as u64) << 8) ^ track as u64,
                )?);
            }
            profiles.push(per_track);
        }
        let config_resolution = config.resolution_m;
        let texture_resolution = config.texture_resolution_m;
        let mut world = World {
            config,
            seed,
            cells,
            ground_m,
            surface_m,
            class,
            objects: vec![],
            course,
            albedo: vec![[0; 3]; texels * texels],
            texels,
            profiles,
            looks,
            light: vec![1.0; cells * cells],
            block_max: vec![],
            inv_resolution: 1.0 / config_resolution,
            inv_texture_resolution: 1.0 / texture_resolution,
        };
        for o in objects {
            world.stamp_object(&o);
            world.objects.push(o);
        }
        world.light = world.light_in(0, cells, 0, cells);
        world.paint(0, texels, 0, texels);
        world.update_block_max();
        Ok(world)
    }

    /// Light on the ground of cells `[i0, i1) × [j0, j1)`, row-major, relative to flat sunlit
    /// ground: the sky's ambient share plus the sun's Lambert term on the hills' slope, the sun
    /// term dropped where a taller surface (a tree, a rock, vegetation) stands between the cell
    /// and the sun. The shadow test marches towards the sun one cell at a time.
    fn light_in(&self, i0: usize, i1: usize, j0: usize, j1: usize) -> Vec<f32> {
        let (n, res) = (self.cells, self.config.resolution_m);
        let light = &self.config.light;
        let (elevation, azimuth) = (light.sun_elevation_deg.to_radians(), light.sun_azimuth_deg.to_radians());
        let sun = [elevation.cos() * azimuth.cos(), elevation.cos() * azimuth.sin(), elevation.sin()];
        let (ambient, direct) = (light.ambient, 1.0 - light.ambient);
        let flat = ambient + direct * sun[2];
        let rise_per_m = elevation.tan();
        let highest = self.surface_m.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b)) as f64;
        let at = |layer: &[f32], i: usize, j: usize| layer[j.min(n - 1) * n + i.min(n - 1)] as f64;
        let width = i1.saturating_sub(i0);
        (0..width * j1.saturating_sub(j0))
            .into_par_iter()
            .map(|k| {
                let (i, j) = (i0 + k % width, j0 + k / width);
                // The ground's normal from central differences of the hills.
                let dx = (at(&self.ground_m, i + 1, j) - at(&self.ground_m, i.saturating_sub(1), j)) / (2.0 * res);
                let dy = (at(&self.ground_m, i, j + 1) - at(&self.ground_m, i, j.saturating_sub(1))) / (2.0 * res);
                let norm = (dx * dx + dy * dy + 1.0).sqrt();
                let lambert = ((-dx * sun[0] - dy * sun[1] + sun[2]) / norm).max(0.0);
                let h0 = at(&self.surface_m, i, j);
                let reach = ((highest - h0) / rise_per_m).min(60.0);
                let (mut x, mut y) = ((i as f64 + 0.5) * res, (j as f64 + 0.5) * res);
                let step = [sun[0] / elevation.cos() * res, sun[1] / elevation.cos() * res];
                let mut lit = true;
                let mut d = res;
                while d <= reach {
                    x += step[0];
                    y += step[1];
                    match self.cell_index(x, y) {
                        Some(c) if self.surface_m[c] as f64 > h0 + d * rise_per_m + 0.05 => {
                            lit = false;
                            break;
                        }
                        Some(_) => {}
                        None => break,
                    }
                    d += res;
                }
                ((ambient + if lit { direct * lambert } else { 0.0 }) / flat) as f32
            })
            .collect()
    }

    /// The factor on the surface profile's amplitude at a point (see [`RoughnessFieldConfig`]).
    pub fn roughness_factor(&self, x: f64, y: f64) -> f64 {
        let field = &self.config.roughness_field;
        if field.variation == 0.0 {
            return 1.0;
        }
        let u = 2.0 * (noise::fractal(self.seed ^ 0x00F1_E1D5, x, y, field.scale_m, 2) - 0.5);
        (field.variation * u.clamp(-1.0, 1.0)).exp()
    }

    fn update_block_max(&mut self) {
        let n = self.cells;
        self.block_max = LEVELS
            .iter()
            .map(|&size| {
                let b = n.div_ceil(size);
                let mut raw = vec![f32::NEG_INFINITY; b * b];
                for j in 0..n {
                    for i in 0..n {
                        let k = (j / size) * b + i / size;
                        raw[k] = raw[k].max(self.surface_m[j * n + i]);
                    }
                }
                let edge_m = self.config.resolution_m * size as f64;
                BlockLevel { edge_m, inv_edge: 1.0 / edge_m, blocks: b, max: raw }
            })
            .collect();
    }

    /// The finest level of the height pyramid: block edge (m), blocks per side, and the highest
    /// surface in each block, row-major.
    pub(crate) fn finest_blocks(&self) -> (f64, usize, &[f32]) {
        let level = &self.block_max[0];
        (level.edge_m, level.blocks, &level.max)
    }

    /// A safe step along a ray from `p` in direction `dir` (unit): the longest distance, over the
    /// blocks of `LEVELS` that contain `p` and whose highest surface is below it, that the ray
    /// stays above that surface: to the block's exit, or (going down) to where it sinks to the
    /// block's top, whichever is nearer. 0 if `p` is not above even the finest block.
    pub fn free_step(&self, p: [f64; 3], dir: [f64; 3]) -> f64 {
        let inv = [1.0 / dir[0], 1.0 / dir[1]];
        self.free_step_inv(p, dir, inv)
    }

    /// [`free_step`](Self::free_step) with the reciprocals of `dir`'s x and y precomputed (per ray).
    pub fn free_step_inv(&self, p: [f64; 3], dir: [f64; 3], inv: [f64; 2]) -> f64 {
        if p[0] < 0.0 || p[1] < 0.0 {
            return 0.0;
        }
        let inv_down = if dir[2] < 0.0 { -1.0 / dir[2] } else { f64::INFINITY };
        let mut best = 0.0f64;
        for level in &self.block_max {
            let (i, j) = ((p[0] * level.inv_edge) as usize, (p[1] * level.inv_edge) as usize);
            if i >= level.blocks || j >= level.blocks {
                break;
            }
            let top = level.max[j * level.blocks + i] as f64;
            // Coarser blocks hold this one, so their tops are no lower: stop at the first above p.
            if p[2] <= top {
                break;
            }
            let t_exit = boundary_distance(p[0], dir[0], inv[0], i, level.edge_m).min(boundary_distance(
                p[1],
                dir[1],
                inv[1],
                j,
                level.edge_m,
            ));
            let t_sink = (p[2] - top) * inv_down;
            best = best.max(t_exit.min(t_sink));
        }
        if best > 0.0 {
            best + 1e-6
        } else {
            0.0
        }
    }

    /// Adds an object after generation (for tests and scripted scenes) and repaints under it.
    pub fn add_object(&mut self, o: Object) {
        self.stamp_object(&o);
        // The object's shadow falls at most (its top over the ground below) / tan(elevation) away.
        let res = self.config.resolution_m;
        let top = o.height_m + self.ground_height(o.centre_m[0], o.centre_m[1])
            - self.ground_m.iter().fold(f32::INFINITY, |a, &b| a.min(b)) as f64;
        let shadow = (top / self.config.light.sun_elevation_deg.to_radians().tan()).min(60.0);
        let reach = 0.5 * o.size_m[0].max(o.size_m[1]) + shadow + 2.0 * res;
        let cell = |c: f64| ((c / res).floor().max(0.0) as usize).min(self.cells);
        let (i0, i1) = (cell(o.centre_m[0] - reach), (cell(o.centre_m[0] + reach) + 1).min(self.cells));
        let (j0, j1) = (cell(o.centre_m[1] - reach), (cell(o.centre_m[1] + reach) + 1).min(self.cells));
        let lit = self.light_in(i0, i1, j0, j1);
        for (k, v) in lit.into_iter().enumerate() {
            let (i, j) = (i0 + k % (i1 - i0), j0 + k / (i1 - i0));
            self.light[j * self.cells + i] = v;
        }
        let r = self.config.texture_resolution_m;
        let reach = reach + r;
        let lo = |c: f64| ((c - reach) / r).floor().max(0.0) as usize;
        let hi = |c: f64| (((c + reach) / r).ceil() as usize).min(self.texels);
        self.paint(lo(o.centre_m[0]), hi(o.centre_m[0]), lo(o.centre_m[1]), hi(o.centre_m[1]));
        self.objects.push(o);
        self.update_block_max();
    }

    /// Writes an object's class and height into the cells it covers.
    fn stamp_object(&mut self, o: &Object) {
        let (config, cells) = (&self.config, self.cells);
        let (class, surface_m, ground_m) = (&mut self.class, &mut self.surface_m, &self.ground_m);
        {
            let half = [o.size_m[0] / 2.0, o.size_m[1] / 2.0];
            let (i0, i1) = (
                ((o.centre_m[0] - half[0]) / config.resolution_m).floor().max(0.0) as usize,
                (((o.centre_m[0] + half[0]) / config.resolution_m).ceil() as usize).min(cells),
            );
            let (j0, j1) = (
                ((o.centre_m[1] - half[1]) / config.resolution_m).floor().max(0.0) as usize,
                (((o.centre_m[1] + half[1]) / config.resolution_m).ceil() as usize).min(cells),
            );
            for j in j0..j1 {
                for i in i0..i1 {
                    let p = [(i as f64 + 0.5) * config.resolution_m, (j as f64 + 0.5) * config.resolution_m];
                    let inside = match o.shape {
                        ObjectShape::Cylinder => course::distance(p, o.centre_m) <= half[0],
                        ObjectShape::Box => {
                            (p[0] - o.centre_m[0]).abs() <= half[0] && (p[1] - o.centre_m[1]).abs() <= half[1]
                        }
                    };
                    if inside {
                        let idx = j * cells + i;
                        class[idx] = o.class as u8;
                        surface_m[idx] = ground_m[idx] + o.height_m as f32;
                    }
                }
            }
        }
    }

    /// Computes the albedo of texels `[ti0, ti1) × [tj0, tj1)` from the class map and the world's looks.
    fn paint(&mut self, ti0: usize, ti1: usize, tj0: usize, tj1: usize) {
        let config = &self.config;
        let (cells, texels, seed) = (self.cells, self.texels, self.seed);
        let ratio = config.texture_resolution_m / config.resolution_m;
        let (class, looks) = (&self.class, &self.looks);
        let width = ti1.saturating_sub(ti0);
        // Light between cell centres, bilinear, so that shadow edges are not cell steps.
        let light_at = |x: f64, y: f64| self.bilinear(&self.light, x, y);
        let painted: Vec<[u8; 3]> = (0..width * tj1.saturating_sub(tj0))
            .into_par_iter()
            .map(|k| {
                let (ti, tj) = (ti0 + k % width, tj0 + k / width);
                let (x, y) =
                    ((ti as f64 + 0.5) * config.texture_resolution_m, (tj as f64 + 0.5) * config.texture_resolution_m);
                let (ci, cj) =
                    (((ti as f64 * ratio) as usize).min(cells - 1), ((tj as f64 * ratio) as usize).min(cells - 1));
                let c = class[cj * cells + ci] as usize;
                let look = &looks[c];
                let contrast = config.classes[c].texture_contrast;
                let n = noise::fractal(seed ^ (0x7E57 + c as u64), x, y, look.scale_m.max(0.5), 3) - 0.5;
                let fine = noise::value(seed ^ (0x9E57 + c as u64), x, y, config.texture_resolution_m * 1.5) - 0.5;
                let shade = (1.0 + 2.0 * contrast * n + 0.5 * contrast * fine) * light_at(x, y);
                let base = if look.patches.is_empty() {
                    [1.0; 3]
                } else {
                    photo_colour(&look.patches, seed ^ (0x5EED + c as u64), x, y, look.scale_m)
                };
                std::array::from_fn(|k| ((look.tint[k] * base[k] * shade).clamp(0.0, 1.0) * 255.0).round() as u8)
            })
            .collect();
        for (k, v) in painted.into_iter().enumerate() {
            let (ti, tj) = (ti0 + k % width, tj0 + k / width);
            self.albedo[tj * texels + ti] = v;
        }
    }

    fn cell_index(&self, x: f64, y: f64) -> Option<usize> {
        let (u, v) = (x * self.inv_resolution, y * self.inv_resolution);
        // Truncation is the floor for the non-negative coordinates that are inside (and is far
        // cheaper: the camera and the lidar look cells up millions of times a second).
        if !(u >= 0.0 && v >= 0.0) || u >= self.cells as f64 || v >= self.cells as f64 {
            None
        } else {
            Some(v as usize * self.cells + u as usize)
        }
    }

    /// Terrain class at a point (the trail class outside the world).
    pub fn class_at(&self, x: f64, y: f64) -> usize {
        self.cell_index(x, y).map_or(0, |i| self.class[i] as usize)
    }

    pub fn is_lethal_at(&self, x: f64, y: f64) -> bool {
        self.config.classes[self.class_at(x, y)].lethal
    }

    fn bilinear(&self, layer: &[f32], x: f64, y: f64) -> f64 {
        let r = self.config.resolution_m;
        let (u, v) = (x / r - 0.5, y / r - 0.5);
        let max = (self.cells - 1) as f64;
        let (u, v) = (u.clamp(0.0, max), v.clamp(0.0, max));
        let (i, j) = (u.floor() as usize, v.floor() as usize);
        let (i1, j1) = ((i + 1).min(self.cells - 1), (j + 1).min(self.cells - 1));
        let (fu, fv) = (u - i as f64, v - j as f64);
        let at = |i: usize, j: usize| layer[j * self.cells + i] as f64;
        let a = at(i, j) + (at(i1, j) - at(i, j)) * fu;
        let b = at(i, j1) + (at(i1, j1) - at(i, j1)) * fu;
        a + (b - a) * fv
    }

    /// Ground height under the wheels (bilinear).
    pub fn ground_height(&self, x: f64, y: f64) -> f64 {
        self.bilinear(&self.ground_m, x, y)
    }

    /// The cell `(i, j)` under a point and the height of its column, as the sensors see it;
    /// None outside the world.
    pub fn column(&self, x: f64, y: f64) -> Option<(usize, usize, f64)> {
        self.cell_index(x, y).map(|k| (k % self.cells, k / self.cells, self.surface_m[k] as f64))
    }

    /// Height the sensors see (nearest cell: objects keep sharp edges).
    pub fn surface_height(&self, x: f64, y: f64) -> f64 {
        match self.cell_index(x, y) {
            Some(i) => self.surface_m[i] as f64,
            None => self.ground_height(x, y),
        }
    }

    pub fn albedo_at(&self, x: f64, y: f64) -> [u8; 3] {
        let (u, v) = (x * self.inv_texture_resolution, y * self.inv_texture_resolution);
        // Truncation is the floor here: negative coordinates are outside anyway.
        if !(u >= 0.0 && v >= 0.0) || u >= self.texels as f64 || v >= self.texels as f64 {
            return [90, 90, 90];
        }
        self.albedo[v as usize * self.texels + u as usize]
    }

    /// Surface profile height of a class on a wheel track at arc length s.
    pub fn profile_height(&self, class: usize, track: usize, s: f64) -> f64 {
        self.profiles[class][track % TRACKS].height(s)
    }

    /// The highest ground on the world's border: outside the world the ground carries the
    /// border's height on ([`ground_height`](Self::ground_height) clamps), so nothing there is higher.
    pub fn border_ground_max(&self) -> f64 {
        let n = self.cells;
        let edge = (0..n).flat_map(|k| [k, (n - 1) * n + k, k * n, k * n + n - 1]);
        edge.map(|idx| self.ground_m[idx]).fold(f32::NEG_INFINITY, f32::max) as f64
    }

    pub fn max_surface_height(&self) -> f64 {
        // The coarsest level's maxima cover every cell.
        self.block_max.last().map_or(f64::INFINITY, |l| l.max.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b)) as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_generate_deterministically_with_all_their_classes() {
        for name in ["offroad", "urban", "park"] {
            let mut cfg = WorldConfig::preset(name).unwrap();
            cfg.size_m = 120.0;
            cfg.course_radius_m = 20.0;
            cfg.texture_resolution_m = 0.2;
            let a = World::generate(cfg.clone(), 7).unwrap();
            let b = World::generate(cfg.clone(), 7).unwrap();
            let c = World::generate(cfg.clone(), 8).unwrap();
            assert_eq!(a.surface_m, b.surface_m);
            assert_eq!(a.albedo, b.albedo);
            assert_ne!(a.albedo, c.albedo, "{name}: two seeds look alike");
            // The course is drivable: no lethal cell along it except the objects placed on purpose.
            let on_course: usize = cfg.objects.iter().map(|o| o.on_course).sum();
            let lethal_on_course = a.course.iter().filter(|p| a.is_lethal_at(p[0], p[1])).count();
            assert!(lethal_on_course <= on_course, "{name}: {lethal_on_course} lethal waypoints");
            let trail = cfg.class_index(&cfg.trail_class).unwrap();
            assert_eq!(a.class_at(a.course[0][0], a.course[0][1]), trail);
        }
    }

    #[test]
    fn impossible_configurations_are_refused_naming_the_field() {
        let bad = |f: &dyn Fn(&mut WorldConfig), field: &str| {
            let mut c = WorldConfig::offroad();
            f(&mut c);
            let e = World::generate(c, 0).unwrap_err().to_string();
            assert!(e.contains(field), "{e} does not name {field}");
        };
        bad(&|c| c.size_m = -5.0, "world.size_m");
        bad(&|c| c.ground[0].class = "lava".into(), "world.ground[0].class");
        bad(&|c| c.objects[0].class = "unicorn".into(), "world.objects[0].class");
        bad(&|c| c.classes[0].iso_class = "Z".into(), "world.classes[0].iso_class");
        bad(&|c| c.objects[1].size_m = [2.0, 1.0], "world.objects[1].size_m");
        bad(&|c| c.course_radius_m = 80.0, "world.course_radius_m");
        assert!(WorldConfig::preset("moon").is_err());
    }
}
