//! What a live viewer is shown at each map update: the camera with the costmap on it, the maps,
//! the range points and the robot with its planned path, on one timeline; and the one viewer
//! there is, a rerun recording (`salon replay --rerun FILE.rrd`, `salon demo --rerun FILE.rrd`;
//! cargo feature `rerun`, which only writes the file: open it with `rerun FILE.rrd`).
//!
//! The recording's entities, on the timeline `time` (seconds since the start of the drive or
//! recording):
//! - `camera/costmap`: the camera frame with the costmap drawn on the ground it sees;
//! - `maps/cost`, `maps/speed`: the costmap and speedmap, one pixel a cell, north up, in the
//!   colours of every map picture ([`layer_image`]);
//! - `world/points`: the range scan, in the maps' (odometry) frame;
//! - `world/robot`: the robot's pose (a transform: x, y, heading);
//! - `world/planned_path`: the path the planner means to drive (the demo; a replay has none).

use crate::picture::figure::{cell_colour, Ramp, RobotMark};
use anyhow::Result;
use salon_core::image::RgbImage;
use salon_core::Maps;

/// One map update, as a viewer shows it.
pub struct ViewFrame<'a> {
    /// Seconds since the start of the drive or the recording.
    pub time_s: f64,
    pub maps: &'a Maps,
    /// The camera frame the maps were made with, the costmap drawn on the ground it sees.
    pub camera_with_costmap: Option<&'a RgbImage>,
    /// The latest range scan, in the maps' (odometry) frame (m).
    pub points_m: &'a [[f64; 3]],
    /// The robot in the maps' frame and the path it planned (empty in a replay).
    pub robot: Option<&'a RobotMark>,
    /// The speedmap's colour scale tops out here (m/s).
    pub max_speed_mps: f64,
}

/// Where view frames go.
pub trait MapViewer {
    fn show(&mut self, frame: &ViewFrame) -> Result<()>;
    /// Writes what is buffered; called once, after the last frame.
    fn finish(&mut self) -> Result<()> {
        Ok(())
    }
}

/// The rerun recording `path` asks for, if it is given: an error that says how to get the
/// feature when this build lacks it.
pub fn rerun_recording(
    path: Option<&std::path::Path>,
    application: &'static str,
) -> Result<Option<Box<dyn MapViewer>>> {
    let Some(path) = path else { return Ok(None) };
    #[cfg(feature = "rerun")]
    {
        Ok(Some(Box::new(rerun_viewer::RerunViewer::create(path, application)?)))
    }
    #[cfg(not(feature = "rerun"))]
    {
        let _ = application;
        anyhow::bail!(
            "--rerun {}: this salon was built without rerun; build it with `cargo build --release -p salon-cli \
             --features rerun`",
            path.display()
        )
    }
}

#[cfg(feature = "rerun")]
mod rerun_viewer {
    use super::{layer_image, MapViewer, ViewFrame};
    use anyhow::{Context, Result};
    use salon_core::maps::layer;
    use std::path::Path;

    pub struct RerunViewer {
        stream: rerun::RecordingStream,
    }

    impl RerunViewer {
        pub fn create(path: &Path, application: &'static str) -> Result<RerunViewer> {
            let stream = rerun::RecordingStreamBuilder::new(application)
                .save(path)
                .with_context(|| format!("cannot write the rerun recording {}", path.display()))?;
            Ok(RerunViewer { stream })
        }
    }

    fn image(image: &salon_core::image::RgbImage) -> rerun::Image {
        rerun::Image::from_rgb24(image.rgb.clone(), [image.width as u32, image.height as u32])
    }

    impl MapViewer for RerunViewer {
        fn show(&mut self, frame: &ViewFrame) -> Result<()> {
            let s = &self.stream;
            s.set_duration_secs("time", frame.time_s);
            if let Some(camera) = frame.camera_with_costmap {
                s.log("camera/costmap", &image(camera))?;
            }
            for (entity, name) in [("maps/cost", layer::COST), ("maps/speed", layer::SPEED)] {
                if let Some(map) = layer_image(frame.maps, name, frame.max_speed_mps) {
                    s.log(entity, &image(&map))?;
                }
            }
            let points = frame.points_m.iter().map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]);
            s.log("world/points", &rerun::Points3D::new(points))?;
            if let Some(robot) = frame.robot {
                let [x, y, yaw] = robot.pose;
                let heading = rerun::RotationAxisAngle::new([0.0, 0.0, 1.0], rerun::Angle::from_radians(yaw as f32));
                let pose = rerun::Transform3D::from_translation_rotation([x as f32, y as f32, 0.0], heading);
                s.log("world/robot", &pose)?;
                if !robot.path.is_empty() {
                    let path: Vec<[f32; 3]> = robot.path.iter().map(|p| [p[0] as f32, p[1] as f32, 0.0]).collect();
                    s.log("world/planned_path", &rerun::LineStrips3D::new([path]))?;
                }
            }
            Ok(())
        }

        fn finish(&mut self) -> Result<()> {
            self.stream.flush_blocking().context("cannot finish the rerun recording")
        }
    }
}

/// A layer of `maps` as an image, one pixel a cell, north up (the grid's row 0 at the bottom), in
/// the colours of every map picture ([`cell_colour`]; unknown cells black). None for a layer the
/// maps do not have.
pub fn layer_image(maps: &Maps, name: &str, max_speed_mps: f64) -> Option<RgbImage> {
    let ramp = Ramp::for_layer(maps, name, max_speed_mps)?;
    let values = maps.layer(name)?.values.as_f32();
    let [nx, ny] = maps.size;
    let mut data = Vec::with_capacity(nx * ny * 3);
    for row in 0..ny {
        let j = ny - 1 - row;
        for i in 0..nx {
            data.extend(cell_colour(maps, &values, j * nx + i, &ramp).unwrap_or([0, 0, 0]));
        }
    }
    Some(RgbImage { width: nx, height: ny, rgb: data })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_layer_image_is_north_up_one_pixel_a_cell() {
        let core = salon_core::maps::CoreLayers {
            cost: vec![0.0; 6],
            speed_mps: vec![0.0; 6],
            ood: vec![false; 6],
            obstacle: vec![false; 6],
            known: vec![false; 6],
        };
        let mut maps = Maps::new([3, 2], 1.0, [0.0, 0.0], core).unwrap();
        // Cell (i = 2, j = 1) known with cost 1: the top right pixel, the cost ramp's hot end.
        let idx = 2 + 3;
        maps.known_mut()[idx] = true;
        maps.cost_mut()[idx] = 1.0;
        let image = layer_image(&maps, salon_core::maps::layer::COST, 5.0).unwrap();
        assert_eq!((image.width, image.height), (3, 2));
        let hot = crate::picture::colour(1.0, Ramp::cost().cold, Ramp::cost().hot);
        assert_eq!(&image.rgb[2 * 3..3 * 3], &hot);
        assert!(image.rgb.iter().enumerate().all(|(k, &v)| (6..9).contains(&k) || v == 0));
        assert!(layer_image(&maps, "no such layer", 5.0).is_none());
    }
}
