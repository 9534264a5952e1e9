//! From the BEV map and the model to the maps: `predict_maps`.

use super::config::{MapsConfig, OodConfig};
use super::layers::{layer, CoreLayers, LayerValues, Maps};
use super::masks::{obstacle_mask, ood_mask, small_obstacle_mask};
use super::model::TraversabilityModel;
use super::morphology::maxpool_known;
use crate::bev::BevMap;
use crate::error::{CoreError, Result};
use rayon::prelude::*;

/// Predicts all maps from the BEV map and an (optional) fitted model.
/// Without a model, every cell takes the unknown-cell defaults.
pub fn predict_maps(
    bev: &BevMap,
    model: Option<&TraversabilityModel>,
    cost_speed_mps: f64,
    alpha_s: f64,
    maps: &MapsConfig,
    ood: &OodConfig,
) -> Result<Maps> {
    predict_maps_at(bev, model, &[cost_speed_mps], alpha_s, maps, ood)
}

/// As [`predict_maps`], with the costmap at `cost_speeds_mps[0]` and, in
/// [`Maps::costs_at`], at each further speed (one evaluation of the kernel serves all).
/// Cells whose descriptor is unchanged since the model's last prediction at a speed are not
/// predicted again.
pub fn predict_maps_at(
    bev: &BevMap,
    model: Option<&TraversabilityModel>,
    cost_speeds_mps: &[f64],
    alpha_s: f64,
    maps: &MapsConfig,
    ood: &OodConfig,
) -> Result<Maps> {
    let Some(&cost_speed_mps) = cost_speeds_mps.first() else {
        return Err(CoreError::Empty("predict_maps_at needs at least one cost speed".into()));
    };
    let grid = bev.grid();
    let size = grid.size();
    let k = bev.descriptor_len();
    let cells = grid.cell_count();
    let known_layer = grid
        .layer_index(crate::bev::KNOWN_LAYER)
        .ok_or_else(|| CoreError::Empty("BEV map lacks its known layer".into()))?;
    // Map order from the circular storage, row by row in parallel; each row is at most two
    // contiguous runs of the storage.
    let nx = size[0];
    let mut descriptors = vec![0.0f32; cells * k];
    let mut known = vec![false; cells];
    let mut storage = vec![0usize; cells];
    let (mut top, mut bottom) = (vec![0.0f32; cells], vec![0.0f32; cells]);
    let layers: Vec<&[f32]> = (0..k).map(|c| grid.raw(c)).collect();
    let known_raw = grid.raw(known_layer);
    let height_layer =
        |name: &str| grid.layer_index(name).ok_or_else(|| CoreError::Empty(format!("BEV map lacks its {name} layer")));
    let (top_raw, bottom_raw) =
        (grid.raw(height_layer(crate::bev::TOP_LAYER)?), grid.raw(height_layer(crate::bev::BOTTOM_LAYER)?));
    descriptors
        .par_chunks_mut(nx * k)
        .zip(known.par_chunks_mut(nx))
        .zip(storage.par_chunks_mut(nx))
        .zip(top.par_chunks_mut(nx).zip(bottom.par_chunks_mut(nx)))
        .enumerate()
        .for_each(|(j, (((row_descriptors, row_known), row_storage), (row_top, row_bottom)))| {
            let positions = grid.buffer_row(j).into_iter().flat_map(|(start, len)| start..start + len);
            for (i, b) in positions.enumerate() {
                row_storage[i] = b;
                row_known[i] = known_raw[b] > 0.5;
                (row_top[i], row_bottom[i]) = (top_raw[b], bottom_raw[b]);
                for (c, layer) in layers.iter().enumerate() {
                    row_descriptors[i * k + c] = layer[b];
                }
            }
        });
    let known_idx: Vec<usize> = (0..cells).filter(|&idx| known[idx]).collect();
    let keys: Vec<usize> = known_idx.par_iter().map(|&idx| storage[idx]).collect();
    let mut known_desc = vec![0.0f32; known_idx.len() * k];
    known_desc.par_chunks_mut(k.max(1)).zip(&known_idx).with_min_len(1024).for_each(|(out, &idx)| {
        out.copy_from_slice(&descriptors[idx * k..(idx + 1) * k]);
    });

    let n_costs = cost_speeds_mps.len();
    let mut costs = vec![vec![maps.unknown_cost as f32; cells]; n_costs];
    let mut speed = vec![maps.unknown_speed_mps as f32; cells];
    if let Some(model) = model {
        let keyed = Some((keys.as_slice(), cells));
        let (c, s) = model.costs_and_speed(
            &known_desc,
            cost_speeds_mps,
            maps.cost_alpha,
            maps.r_max,
            alpha_s,
            maps.cvar_form,
            keyed,
        )?;
        // A non-finite prediction is treated as unknown (the reference writes 0, i.e. free).
        let finite_or = |v: f64, unknown: f64| if v.is_finite() { v as f32 } else { unknown as f32 };
        costs.par_iter_mut().zip(&c).for_each(|(map, predicted)| {
            for (&idx, &v) in known_idx.iter().zip(predicted) {
                map[idx] = maps.written_cost(finite_or(maps.cost_scale * v, maps.unknown_cost));
            }
        });
        match &s {
            Some(s) => known_idx.iter().zip(s).for_each(|(&idx, &v)| speed[idx] = finite_or(v, maps.unknown_speed_mps)),
            None => known_idx.iter().for_each(|&idx| speed[idx] = maps.warmup_speed_mps as f32),
        }
        if maps.maxpool_speedmap && model.has_speed_model() {
            speed = maxpool_known(&speed, &known, size);
        }
    }
    let ood_cells = ood_mask(&descriptors, k, &known, size, ood);
    let mut obstacle = if maps.obstacle_step_m > 0.0 {
        obstacle_mask(&top, &bottom, &known, size, maps.obstacle_step_m, maps.obstacle_neighbourhood_cells)
    } else {
        vec![false; cells]
    };
    if maps.small_obstacle_step_m > 0.0 {
        let small = small_obstacle_mask(&top, &bottom, &known, size, grid.resolution_m(), maps);
        obstacle.iter_mut().zip(small).for_each(|(o, s)| *o |= s);
    }
    let lethal = |idx: usize| ood_cells[idx] || obstacle[idx];
    costs.par_iter_mut().for_each(|map| {
        map.par_chunks_mut(nx).enumerate().for_each(|(j, row)| {
            for (i, v) in row.iter_mut().enumerate() {
                if lethal(j * nx + i) {
                    *v = maps.lethal_cost as f32;
                }
            }
        })
    });
    let top_speed = maps.max_velocity_mps as f32;
    speed.par_iter_mut().with_min_len(4096).for_each(|v| *v = v.clamp(0.0, top_speed));
    let mut costs = costs.into_iter();
    let cost = costs.next().unwrap_or_default();
    let mut out = Maps::new(
        size,
        grid.resolution_m(),
        grid.origin_m(),
        CoreLayers { cost, speed_mps: speed, ood: ood_cells, obstacle, known },
    )?;
    out.costs_at = cost_speeds_mps[1..].iter().copied().zip(costs).collect();
    out.alpha_s = alpha_s;
    out.cost_speed_mps = cost_speed_mps;
    // The lidar's heights, for whoever looks at the maps (and for the geometric channels to come).
    out.add_layer(layer::TOP_Z, LayerValues::Scalar(top))?;
    out.add_layer(layer::BOTTOM_Z, LayerValues::Scalar(bottom))?;
    let relief_raw = grid.raw(height_layer(crate::bev::SCAN_RELIEF_LAYER)?);
    out.add_layer(layer::SCAN_RELIEF, LayerValues::Scalar(storage.iter().map(|&b| relief_raw[b]).collect()))?;
    Ok(out)
}
