//! The compiled-in texture patches are exactly what their sources give (provenance), and the
//! bank refuses names it does not hold.

use salon_core::image::RgbImage;
use salon_sim::textures::{cut, decode_png, patch_named, PATCHES};
use std::path::PathBuf;

fn real_data() -> Option<PathBuf> {
    let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/real"));
    if dir.is_dir() {
        Some(dir)
    } else {
        assert!(std::env::var("CI").is_err(), "CI must have the real data beside the checkout: {}", dir.display());
        eprintln!("skipped: no real data at {}", dir.display());
        None
    }
}

#[test]
fn every_patch_is_the_averaged_rectangle_of_its_real_source_image() {
    let Some(data) = real_data() else { return };
    for source in &PATCHES {
        let image = decode_png(&std::fs::read(data.join(source.source)).unwrap(), source.source).unwrap();
        let (w, rgb) = (image.width, &image.rgb);
        let recut = cut(source, &image).unwrap();
        let committed = decode_png(source.file, source.name).unwrap();
        assert_eq!(recut, committed, "{} differs from its source's rectangle", source.name);
        // Averaging by hand at one pixel: the block mean of the source.
        let d = source.downsample;
        let mut sum = 0u32;
        for dy in 0..d {
            for dx in 0..d {
                sum += rgb[((source.y + dy) * w + source.x + dx) * 3] as u32;
            }
        }
        assert_eq!(committed.rgb[0] as u32, (sum + (d * d) as u32 / 2) / (d * d) as u32, "{}", source.name);
    }
}

#[test]
fn patches_decode_to_their_sizes_and_unknown_names_are_refused() {
    for source in &PATCHES {
        let patch = patch_named(source.name).unwrap();
        assert_eq!((patch.width, patch.height), (source.width / source.downsample, source.height / source.downsample));
        let mean = patch.mean();
        assert!(mean.iter().all(|&m| m > 0.02 && m < 0.98), "{}: mean colour {mean:?}", source.name);
    }
    let e = patch_named("lava_a").unwrap_err().to_string();
    assert!(e.contains("lava_a") && e.contains("gravel_a"), "{e}");
    let bad = salon_sim::textures::PatchSource { width: 10, downsample: 3, ..PATCHES[0] };
    let blank = RgbImage { width: 1440, height: 1080, rgb: vec![0; 1440 * 1080 * 3] };
    assert!(cut(&bad, &blank).is_err());
    let outside = salon_sim::textures::PatchSource { x: 1400, ..PATCHES[0] };
    assert!(cut(&outside, &blank).unwrap_err().to_string().contains("leaves"));
}
