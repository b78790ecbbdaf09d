//! The plots of `evaluate --plot DIR`: error versus distance, and the error map on the
//! z = 0 plane.

use std::path::Path;

use anyhow::Context;
use emtrack_core::nalgebra::Vector3;
use emtrack_sim::evaluate::{METHODS, PointResult as Item};
use emtrack_sim::stats::rms;

/// Writes `error_vs_distance.svg` and `error_map_z0.svg` into `dir`.
pub fn plots(dir: &Path, items: &[Item], points: &[Vector3<f64>], step: f64) -> anyhow::Result<()> {
    use plotters::prelude::*;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let svg_err = |e: &dyn std::fmt::Display| anyhow::anyhow!("plot: {e}");

    // 1. Position RMS error versus distance, per method, with the bound.
    let path = dir.join("error_vs_distance.svg");
    {
        let root = SVGBackend::new(&path, (900, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| svg_err(&e))?;
        // One dot per grid point: RMS over its orientations and trials.
        let per_point = |f: &dyn Fn(&Item) -> Vec<f64>| -> Vec<(f64, f64)> {
            (0..points.len())
                .filter_map(|i| {
                    let its: Vec<&Item> = items.iter().filter(|it| it.point == i).collect();
                    let v: Vec<f64> = its.iter().flat_map(|it| f(it)).collect();
                    (!v.is_empty()).then(|| (its[0].distance_m, rms(&v) * 1e3))
                })
                .collect()
        };
        let series: Vec<(usize, Vec<(f64, f64)>)> = (1..3)
            .map(|m| (m, per_point(&|it| it.position_err[m].clone())))
            .collect();
        let bound = per_point(&|it| vec![it.crb_position_m]);
        let all_y = series
            .iter()
            .flat_map(|(_, v)| v.iter().map(|p| p.1))
            .chain(bound.iter().map(|p| p.1));
        let y_max = all_y.fold(0.0f64, f64::max).max(1e-6) * 1.1;
        let x_max = items.iter().map(|it| it.distance_m).fold(0.0f64, f64::max) * 1.05;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Position error versus distance (RMS per grid point)",
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..x_max, 0.0..y_max)
            .map_err(|e| svg_err(&e))?;
        chart
            .configure_mesh()
            .max_light_lines(1)
            .x_desc("distance from the transmitter R (m)")
            .y_desc("position RMS error (mm)")
            .draw()
            .map_err(|e| svg_err(&e))?;
        let colours = [RED, BLUE, GREEN];
        for (m, pts) in &series {
            let c = colours[*m];
            chart
                .draw_series(pts.iter().map(|&(x, y)| Circle::new((x, y), 2, c.filled())))
                .map_err(|e| svg_err(&e))?
                .label(METHODS[*m])
                .legend(move |(x, y)| Circle::new((x, y), 4, c.filled()));
        }
        chart
            .draw_series(bound.iter().map(|&(x, y)| Cross::new((x, y), 3, BLACK)))
            .map_err(|e| svg_err(&e))?
            .label("Cramér–Rao bound")
            .legend(|(x, y)| Cross::new((x, y), 4, BLACK));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(|e| svg_err(&e))?;
        root.present().map_err(|e| svg_err(&e))?;
    }

    // 2. Error map on the z = 0 plane: refined position RMS over orientations.
    let path = dir.join("error_map_z0.svg");
    {
        let on_plane: Vec<(f64, f64, f64, f64)> = points
            .iter()
            .enumerate()
            .filter(|(_, p)| p.z.abs() < 1e-9)
            .map(|(i, p)| {
                let errs: Vec<f64> = items
                    .iter()
                    .filter(|it| it.point == i)
                    .flat_map(|it| it.position_err[2].iter().copied())
                    .collect();
                let iso: Vec<f64> = items
                    .iter()
                    .filter(|it| it.point == i)
                    .flat_map(|it| it.position_err[0].iter().copied())
                    .collect();
                (p.x, p.y, rms(&errs) * 1e3, rms(&iso) * 1e3)
            })
            .collect();
        let root = SVGBackend::new(&path, (900, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| svg_err(&e))?;
        let (left, right) = root.split_horizontally(450);
        for (panel, (area, col, title)) in [
            (left, 2usize, "refined (ML)"),
            (right, 3usize, "isotropic closed form"),
        ]
        .into_iter()
        .enumerate()
        {
            let _ = panel;
            if on_plane.is_empty() {
                continue;
            }
            let value = |t: &(f64, f64, f64, f64)| if col == 2 { t.2 } else { t.3 };
            let vmax = on_plane.iter().map(value).fold(0.0f64, f64::max).max(1e-9);
            let vmin = on_plane.iter().map(value).fold(f64::INFINITY, f64::min);
            let (x0, x1) = on_plane
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |a, t| {
                    (a.0.min(t.0), a.1.max(t.0))
                });
            let (y0, y1) = on_plane
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |a, t| {
                    (a.0.min(t.1), a.1.max(t.1))
                });
            let h = step / 2.0;
            let mut chart = ChartBuilder::on(&area)
                .caption(
                    format!("{title}: position RMS on z = 0, {vmin:.2}–{vmax:.2} mm"),
                    ("sans-serif", 16),
                )
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(50)
                .build_cartesian_2d((x0 - h)..(x1 + h), (y0 - h)..(y1 + h))
                .map_err(|e| svg_err(&e))?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc("x (m)")
                .y_desc("y (m)")
                .draw()
                .map_err(|e| svg_err(&e))?;
            chart
                .draw_series(on_plane.iter().map(|t| {
                    // Blue (low) to red (high), linear in the error.
                    let f = ((value(t) - vmin) / (vmax - vmin).max(1e-12)).clamp(0.0, 1.0);
                    let colour = RGBColor(
                        (255.0 * f) as u8,
                        (80.0 * (1.0 - f)) as u8,
                        (255.0 * (1.0 - f)) as u8,
                    );
                    Rectangle::new([(t.0 - h, t.1 - h), (t.0 + h, t.1 + h)], colour.filled())
                }))
                .map_err(|e| svg_err(&e))?;
        }
        root.present().map_err(|e| svg_err(&e))?;
    }
    Ok(())
}
