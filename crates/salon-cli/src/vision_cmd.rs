//! `salon codebook fit`: codebooks from images.

use crate::backbone_args::BackboneArgs;
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use salon_core::camera::Pinhole;
use salon_core::codebook::{KMeansConfig, KMeansMetric};
use salon_core::transform::Rigid;
use salon_io::image::read_png;
use salon_vision::camera::{project_points, ProjectionConfig};
use salon_vision::labels::{fit_codebook, fit_codebook_masked, hit_mask, parse_points, PointCalibration};
use std::path::PathBuf;

#[derive(Args)]
pub struct CodebookArgs {
    #[command(subcommand)]
    action: CodebookAction,
}

#[derive(Subcommand)]
enum CodebookAction {
    /// Fit k-means centres on feature pixels sampled from the PNG images in a folder.
    Fit {
        #[arg(long)]
        images: PathBuf,
        #[arg(long, default_value_t = 8)]
        k: usize,
        #[command(flatten)]
        backbone: BackboneArgs,
        /// Feature pixels sampled per image.
        #[arg(long, default_value_t = 5000)]
        samples: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// L2-normalise features (cosine k-means, as the reference does for DINOv2).
        #[arg(long)]
        cosine: bool,
        /// A folder of point clouds (`STEM.bin`, float32 records) beside the images (`STEM.png`):
        /// only feature pixels hit by points are sampled. Needs --calib.
        #[arg(long)]
        points: Option<PathBuf>,
        /// TOML with `floats_per_point`, `camera_from_sensor` (4 × 4 rows) and `[camera]` fx, fy, cx, cy, width, height.
        #[arg(long)]
        calib: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
    },
}

pub fn run_codebook(args: CodebookArgs) -> Result<()> {
    let CodebookAction::Fit { images, k, backbone, samples, seed, cosine, points, calib, out } = args.action;
    let backbone = backbone.spec()?.build()?;
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&images)
        .with_context(|| format!("cannot list {}", images.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
        .collect();
    paths.sort();
    if paths.is_empty() {
        bail!("no .png image in {}", images.display());
    }
    let loaded = paths.iter().map(|p| read_png(p)).collect::<std::result::Result<Vec<_>, _>>()?;
    let kmeans = KMeansConfig {
        k,
        seed,
        metric: if cosine { KMeansMetric::Cosine } else { KMeansMetric::Euclidean },
        normalise_features: cosine,
        ..KMeansConfig::default()
    };
    let codebook = match (&points, &calib) {
        (None, None) => fit_codebook(&loaded, backbone.as_ref(), samples, &kmeans)?,
        (Some(dir), Some(calib)) => {
            let text = std::fs::read_to_string(calib).with_context(|| format!("cannot read {}", calib.display()))?;
            let cal: PointCalibration =
                toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", calib.display()))?;
            let camera_from_sensor = Rigid::from_rows(&cal.camera_from_sensor, "calib.toml camera_from_sensor")?;
            let mut masked = vec![];
            let mut hits = 0;
            for (path, image) in paths.iter().zip(&loaded) {
                let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                let cloud = dir.join(format!("{stem}.bin"));
                let mask = if cloud.exists() {
                    let bytes = std::fs::read(&cloud).with_context(|| format!("cannot read {}", cloud.display()))?;
                    let pts = parse_points(&bytes, cal.floats_per_point, &cloud.display().to_string())?;
                    let camera = Pinhole { width: image.width, height: image.height, ..cal.camera };
                    let (features, k) = backbone.features_with_intrinsics(image, &camera)?;
                    let projected =
                        project_points(&pts, &camera_from_sensor, &k, &features, &ProjectionConfig::default())?;
                    let m = hit_mask(&projected, features.width, features.height);
                    hits += m.iter().filter(|&&b| b).count();
                    Some(m)
                } else {
                    tracing::info!("no {}; sampling all of {}", cloud.display(), path.display());
                    None
                };
                masked.push((image, mask));
            }
            println!("{hits} feature pixels hit by points");
            fit_codebook_masked(&masked, backbone.as_ref(), samples, &kmeans)?
        }
        _ => bail!("--points and --calib go together"),
    };
    salon_io::atomic::write(&out, codebook.to_bytes()).with_context(|| format!("cannot write {}", out.display()))?;
    println!(
        "fitted {k} centres on {} images ({} channels, backbone `{}`): inertia {:.4}, {} iterations → {}",
        loaded.len(),
        codebook.dim,
        codebook.metadata,
        codebook.inertia,
        codebook.iterations,
        out.display()
    );
    Ok(())
}
