//! `kneeprep all --then-simulate` (after the model) and `kneeprep simulate RUN` (a model an
//! `all` run wrote): the contact assessment, the slack-length calibration and passive flexion
//! (SPEC sections 6–7).
//!
//! Writes into the run directory: `assessment.json`; `slack_lengths.csv`
//! (`fiber,structure,l_e_mm,l0_mm,percent_of_le`, l_e in the settled extension state) and
//! `calibration.json`; and, every `output_step_deg` of the femur's rotation:
//! - `kinematics.csv`: the Grood–Suntay coordinates
//!   `flexion_deg,varus_deg,internal_deg,medial_mm,anterior_mm,proximal_mm` and the femur's
//!   prescribed rotation `femur_rotation_deg` (the key of the other files);
//! - `ligament_forces.csv`: `flexion_deg` (the femur's rotation) and `<structure>_N`, the
//!   magnitude of the vector sum of each structure's fibre forces, `sMCL_N` being its proximal
//!   part's (its distal part's with the proximal resected; no column for a resected
//!   structure); `fiber_forces.csv`: every fibre's tension; `fiber_lengths.csv`: every
//!   fibre's length between its two attachment points (mm), the one its force law reads;
//! - `contact_forces.csv`: the summed contact forces by group (medial and lateral
//!   tibiofemoral, each meniscus against the femoral and the tibial cartilage, …);
//! - `convergence.csv`: per row the residuals, Newton iterations and full evaluations of the
//!   system spent reaching it (failed attempts included), smallest increment, the last
//!   Newton update's Euclidean norm (mm and rad together) and `noise_limited`: the solution
//!   was accepted at the contact force's granularity (or, dynamic method, a step of the
//!   smallest allowed size exceeded the error tolerance on the way to it), `retried_steps`
//!   and `last_retried`: how many steps on the way did not converge and were retried at half
//!   the increment, and the last one's angle, increment, residual, its largest coordinate and
//!   the largest forces (quoted); drawn as `plots/convergence.png`;
//! - `contact_points.csv`: where the femur bears on each plateau, the medial and lateral
//!   tibiofemoral centres of pressure in TibCS (`medial_anterior_mm,medial_lateral_mm,…`,
//!   anterior positive on either side; empty while a plateau carries no force);
//! - `poses.csv`: `time` (s) and every body's pose as `<body>_T11 … <body>_T44` (mm);
//! - `sanity.json`: the physiological checks of the run, judged and measured
//!   ([`sanity::Sanity`]), and the lines the femur turned about on the tibia
//!   ([`flexion::FlexionAxis`]);
//! - `plots/`: the CSVs drawn (PNG and SVG), and `knee_poses.png`, the model in its poses
//!   (see [`crate::report::render::sheet`]).
//!
//! A calibration that misses a target stops the run (after `calibration.json` is written)
//! unless `--allow-uncalibrated`, which marks every output file's name with `_uncalibrated`.

use std::fmt::Write as _;
use std::path::Path;

use image::{Rgb, RgbImage};
use nalgebra::Vector3;
use serde::Serialize;

use crate::config::Pipeline;
use crate::error::{output, Error};
use crate::frames::grood_suntay::side_sign;
use crate::io;
use crate::model::BodyKind;
use crate::model::{KneeModel, ModelGeometry};
use crate::progress::Ui;
use crate::report::plots::{self, Picture, Plot, Series};
use crate::report::render;
use crate::simulate::assessment::{self, Assessment};
use crate::simulate::calibration::{self, Calibration};
use crate::simulate::flexion::{self, FlexionRow};
use crate::simulate::sanity::{self, Sanity};
use crate::simulate::statics::StaticsOptions;
use crate::simulate::system::System;
use crate::simulate::through_bone::{self, BoneDepths};
use crate::simulate::{dynamics, options::Method};

/// `kneeprep simulate`: the simulation of a model `kneeprep all` wrote into `run_dir`
/// (`model.json` and its `model/` meshes, read as they are there, edited or not) with the
/// `[simulate]` options and `[model]`'s through-bone check of the pipeline file at
/// `pipeline_path`; the outputs go into `out_dir`, and when that is another directory, the
/// pipeline as run (`resolved.toml`) too.
pub fn run_saved(
    run_dir: &Path,
    pipeline_path: &Path,
    out_dir: &Path,
    allow_uncalibrated: bool,
    ui: &Ui,
) -> Result<SimulationRun, Error> {
    let model = super::model::read(&run_dir.join("model.json"))?;
    let geometry = super::model::read_geometry(&model, run_dir)?;
    let pipeline = &Pipeline::load(pipeline_path)?;
    let own = pipeline_path == run_dir.join("resolved.toml");
    if !own
        && !same_structures(
            &pipeline.model.resected_structures,
            &model.resected_structures,
        )
    {
        return Err(Error::Config(crate::config::ConfigError {
            path: pipeline_path.to_path_buf(),
            message: format!(
                "[model] resected_structures is {:?}, but the model in {} leaves out {:?}: \
                 kneeprep simulate takes only [simulate] from another pipeline file, expected \
                 the model's list (kneeprep all builds a model with this one)",
                pipeline.model.resected_structures,
                run_dir.display(),
                model.resected_structures
            ),
        }));
    }
    if !same_directory(run_dir, out_dir) {
        let path = out_dir.join("resolved.toml");
        io::atomic::write_bytes(&path, pipeline.to_toml().as_bytes()).map_err(output(&path))?;
    }
    run(pipeline, &model, &geometry, out_dir, allow_uncalibrated, ui)
}

/// Whether two lists name the same structures, in any order.
fn same_structures(a: &[String], b: &[String]) -> bool {
    let sorted = |list: &[String]| {
        let mut list = list.to_vec();
        list.sort();
        list
    };
    sorted(a) == sorted(b)
}

/// Whether two paths name one directory (an absent one is no other's).
pub fn same_directory(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// Why the simulation stopped.
#[derive(Debug, thiserror::Error)]
pub enum SimulationError {
    #[error("the model cannot be simulated: {0}")]
    Model(String),
    #[error("contact assessment: the equilibrium at full extension did not converge (residual {force:.3} N at {worst}; largest forces {dominant})")]
    Assessment {
        force: f64,
        worst: String,
        dominant: String,
    },
    #[error("slack-length calibration: {0}")]
    Calibration(String),
    #[error("slack-length calibration missed its targets within ±{bound} % ({groups}); see calibration.json, or pass --allow-uncalibrated")]
    Uncalibrated { bound: f64, groups: String },
    #[error("{source}{hint}")]
    Flexion {
        source: flexion::FlexionError,
        /// What may carry the sweep past the angle.
        hint: String,
    },
}

/// What the run produced.
pub struct SimulationRun {
    pub assessment: Assessment,
    pub calibration: Calibration,
    pub rows: Vec<FlexionRow>,
    pub system: System,
    pub sanity: Sanity,
    /// Wall-clock seconds of each phase: assessment, calibration, passive flexion.
    pub timings_s: Vec<(String, f64)>,
}

/// Run the simulation of `model` and write its outputs into `out_dir`.
pub fn run(
    pipeline: &Pipeline,
    model: &KneeModel,
    geometry: &ModelGeometry,
    out_dir: &Path,
    allow_uncalibrated: bool,
    ui: &Ui,
) -> Result<SimulationRun, Error> {
    let options = &pipeline.simulate;
    let mut system =
        System::new(model, geometry).map_err(|m| Error::Simulation(SimulationError::Model(m)))?;

    let mut timings_s: Vec<(String, f64)> = vec![];
    let mut clock = std::time::Instant::now();
    // The seconds since the last lap, under `name`.
    let mut lap = |name: &str| {
        let lap = (name.to_string(), clock.elapsed().as_secs_f64());
        clock = std::time::Instant::now();
        lap
    };
    let bar = ui.bar(3, "setting up");
    bar.set_message("contact assessment");
    let assessment = assessment::assess(
        &mut system,
        &options.statics,
        options.assessment_force_limit_n,
    )
    .map_err(|e| {
        Error::Simulation(SimulationError::Assessment {
            force: e.force_residual_n,
            worst: e.worst,
            dominant: e.dominant.join(", "),
        })
    })?;
    write_json(&out_dir.join("assessment.json"), &assessment)?;
    for action in &assessment.actions {
        ui.detail(&format!("assessment: {action}"));
    }
    for pair in assessment.pairs.iter().filter(|p| p.over_limit) {
        ui.note(&format!(
            "contact assessment: {} carries {:.2} N at the settled state, above the {} N limit (see assessment.json)",
            pair.pair, pair.force_after_n, assessment.force_limit_n
        ));
    }
    timings_s.push(lap("contact assessment"));
    bar.inc(1);
    bar.set_message("slack-length calibration");
    let settled = assessment.settled.clone().expect("assessment settles");
    let calibration = calibration::calibrate(
        &mut system,
        &settled,
        &options.statics,
        &options.calibration,
    )
    .map_err(|e| Error::Simulation(SimulationError::Calibration(e.to_string())))?;
    system.set_slack_lengths(&calibration.slack_lengths_mm);
    let suffix = if calibration.converged {
        ""
    } else {
        "_uncalibrated"
    };
    write_json(
        &out_dir.join(format!("calibration{suffix}.json")),
        &calibration,
    )?;
    for g in &calibration.groups {
        ui.detail(&format!(
            "calibration: {} {:.3} N of {} N at x = {:.2} %",
            g.group, g.achieved_n, g.target_n, g.percent
        ));
    }
    if !calibration.converged && !allow_uncalibrated {
        let groups: Vec<String> = calibration
            .groups
            .iter()
            .filter(|g| !g.met)
            .map(|g| {
                format!(
                    "{} {:.2} N of {} N at x = {:.1} %",
                    g.group, g.achieved_n, g.target_n, g.percent
                )
            })
            .collect();
        return Err(Error::Simulation(SimulationError::Uncalibrated {
            bound: options.calibration.max_percent,
            groups: groups.join(", "),
        }));
    }
    let extension = system.evaluate(&settled).fibre_length_mm;
    write_text(
        &out_dir.join(format!("slack_lengths{suffix}.csv")),
        &slack_lengths_csv(&system, &extension, &calibration.slack_lengths_mm),
    )?;
    timings_s.push(lap("slack-length calibration"));
    bar.inc(1);
    bar.finish_and_clear();

    let start = calibration
        .equilibrium
        .as_ref()
        .expect("calibration ends at an equilibrium")
        .configuration
        .clone();
    let steps = (options.flexion_max_deg / options.output_step_deg).round() as u64;
    let bar = ui.bar(steps, "passive flexion");
    let sweep = flexion::Sweep {
        flexion_max_deg: options.flexion_max_deg,
        output_step_deg: options.output_step_deg,
        increment_deg: options.increment_deg,
        max_halvings: options.max_halvings,
        rate_deg_per_s: options.rate_deg_per_s,
        wedge_damping: (options.wedge_damping_n_s_per_mm > 0.0)
            .then_some(options.wedge_damping_n_s_per_mm),
        statics: &options.statics,
    };
    let progress = |deg: f64| bar.set_position((deg / options.output_step_deg).round() as u64);
    let rows = match options.method {
        Method::QuasiStatic => flexion::sweep(&system, &start, &sweep, &progress),
        Method::Dynamic => dynamics::sweep(&system, &start, &sweep, &options.dynamic, &progress),
    }
    .map_err(|source| {
        Error::Simulation(SimulationError::Flexion {
            source,
            hint: stop_hint(options),
        })
    })?;
    bar.finish_and_clear();
    timings_s.push(lap("passive flexion"));
    let bone_depths =
        through_bone::bone_depths(&system, geometry, &rows, pipeline.model.insertion_skip_mm());
    let sanity = sanity::measure(
        &system,
        &rows,
        &bone_depths,
        pipeline.model.through_bone_tolerance_mm,
        &calibration,
    );
    timings_s.push(lap("sanity checks"));
    for (name, seconds) in &timings_s {
        ui.detail(&format!("{name}: {seconds:.1} s"));
    }
    for r in rows.iter().filter(|r| (r.flexion_deg % 10.0).abs() < 1e-9) {
        ui.detail(&format!(
            "flexion {:>5.1}°: {} iterations, residual {:.3} N / {:.3} N·mm, smallest increment {}°",
            r.flexion_deg, r.iterations, r.force_residual_n, r.moment_residual_n_mm, r.increment_deg
        ));
    }

    let file = |name: &str| out_dir.join(format!("{name}{suffix}.csv"));
    write_text(&file("kinematics"), &kinematics_csv(&rows))?;
    write_text(&file("ligament_forces"), &ligament_csv(&system, &rows))?;
    write_text(
        &file("fiber_forces"),
        &fibre_csv(&system, &rows, "N", |r| &r.evaluation.fibre_tension_n),
    )?;
    write_text(
        &file("fiber_lengths"),
        &fibre_csv(&system, &rows, "mm", |r| &r.evaluation.fibre_length_mm),
    )?;
    write_text(&file("contact_forces"), &contact_csv(&system, &rows))?;
    write_text(&file("convergence"), &convergence_csv(&rows))?;
    write_text(&file("contact_points"), &contact_points_csv(&system, &rows))?;
    write_text(
        &file("poses"),
        &poses_csv(&system, &rows, options.rate_deg_per_s),
    )?;
    write_plots(
        &system,
        &rows,
        &calibration,
        (&bone_depths, pipeline.model.through_bone_tolerance_mm),
        &options.statics,
        out_dir,
        suffix,
    )?;
    let (sheet, animation) = knee_pictures(&system, geometry, &rows);
    let poses_png = out_dir.join(format!("plots/knee_poses{suffix}.png"));
    io::atomic::write_bytes(&poses_png, &io::picture::png(&sheet)).map_err(output(&poses_png))?;
    let flexion_gif = out_dir.join(format!("plots/knee_flexion{suffix}.gif"));
    io::atomic::write_bytes(&flexion_gif, &animation).map_err(output(&flexion_gif))?;
    timings_s.push(lap("outputs and pictures"));
    write_json(&out_dir.join(format!("sanity{suffix}.json")), &sanity)?;
    if let Some(summary) = retried_summary(&rows) {
        ui.note(&summary);
    }
    ui.note(&checks_summary(&sanity.checks));
    ui.note(&format!(
        "passive flexion to {}° written to {}",
        options.flexion_max_deg,
        file("kinematics").display()
    ));
    Ok(SimulationRun {
        assessment,
        calibration,
        rows,
        system,
        sanity,
        timings_s,
    })
}

/// The physiological checks in a line or three for the terminal: how many were met, and
/// what each one not met measured.
fn checks_summary(checks: &[sanity::Check]) -> String {
    let missed: Vec<String> = checks
        .iter()
        .filter(|c| !c.met)
        .map(|c| format!("  {}: {} (expected {})", c.check, c.measured, c.expected))
        .collect();
    let met = checks.len() - missed.len();
    let mut line = format!(
        "physiological checks: {met} of {} met (sanity.json)",
        checks.len()
    );
    if !missed.is_empty() {
        line.push_str("; not met:\n");
        line.push_str(&missed.join("\n"));
    }
    line
}

/// What to try when a sweep stops, for its error message. A quasi-static sweep stops where no
/// equilibrium lies near the last one, as where a meniscus snaps through; damping the wedges
/// more, or integrating the motion, carries it past (both did on lenhart2015 with another
/// flexion axis, which had stopped at 119.9°). An integration stops where its smallest step
/// cannot follow the motion: a smaller one can (on lenhart2015 with the PCL resected, which
/// stops at 4.4° quasi-statically and at 5.8° with 6 halvings, 10 carried it to 130°).
fn stop_hint(options: &crate::simulate::options::SimulateOptions) -> String {
    let suggestion = match options.method {
        Method::QuasiStatic => format!(
            ". If something snaps through there, more damping of the wedges ([simulate] \
             wedge_damping_n_s_per_mm, {} now) or method = \"dynamic\" may carry the sweep past",
            options.wedge_damping_n_s_per_mm
        ),
        Method::Dynamic => format!(
            ". If the knee moves fast there, a smaller smallest step ([simulate] max_halvings, \
             {} now) may carry the integration past",
            options.max_halvings
        ),
    };
    format!(
        "{suggestion}; `kneeprep simulate RUN --pipeline P.toml --out DIR` tries other \
         [simulate] options on the model in RUN, without rebuilding it"
    )
}

/// The steps of the sweep that did not converge and were retried, in a sentence for the
/// terminal (repeats at one angle counted once with their number); `None` for none.
fn retried_summary(rows: &[FlexionRow]) -> Option<String> {
    let mut places: Vec<(String, usize)> = vec![];
    for e in rows.iter().flat_map(|r| &r.retried) {
        let angle = format!("{:.2}°", e.angle_deg);
        match places.last_mut() {
            Some((last, n)) if *last == angle => *n += 1,
            _ => places.push((angle, 1)),
        }
    }
    if places.is_empty() {
        return None;
    }
    let listed: Vec<String> = places
        .iter()
        .map(|(angle, n)| match n {
            1 => angle.clone(),
            n => format!("{angle} ({n}×)"),
        })
        .collect();
    Some(format!(
        "passive flexion: {} steps did not converge and were retried at half the increment \
         (at {}); convergence.csv names the last one on the way to each output angle and its \
         residual",
        places.iter().map(|(_, n)| n).sum::<usize>(),
        listed.join(", ")
    ))
}

/// A grey horizontal line at `value` over the sweep of `rows` (a tolerance, a limit).
fn level_line(name: &str, value: f64, rows: &[FlexionRow]) -> Series {
    let last_deg = rows.last().map_or(0.0, |r| r.flexion_deg);
    Series {
        name: name.into(),
        points: vec![(0.0, value), (last_deg, value)],
        highlight: false,
    }
}

/// `plots/{kinematics,ligament_forces,contact_forces,calibration,fibres_in_bone,
/// convergence,fibre_strains}{suffix}.{png,svg}`; the kinematics picture's sixth panel is
/// `contact_points.csv`'s anterior positions, the convergence picture `convergence.csv`, the
/// strains `fiber_lengths.csv` over `slack_lengths.csv`.
fn write_plots(
    system: &System,
    rows: &[FlexionRow],
    calibration: &Calibration,
    (bone_depths, tolerance_mm): (&BoneDepths, f64),
    statics: &StaticsOptions,
    out_dir: &Path,
    suffix: &str,
) -> Result<(), Error> {
    let x = |r: &FlexionRow| r.flexion_deg;
    let coordinate = |title: &str, unit: &str, f: &dyn Fn(&FlexionRow) -> f64| Plot {
        title: title.into(),
        x_label: "femur rotation (deg)".into(),
        y_label: unit.into(),
        series: vec![Series {
            name: title.into(),
            points: rows.iter().map(|r| (x(r), f(r))).collect(),
            highlight: true,
        }],
    };
    let kinematics = plots::render(
        &[
            coordinate("varus", "varus (deg)", &|r| {
                r.coordinates.varus_rad.to_degrees()
            }),
            coordinate("internal rotation", "internal (deg)", &|r| {
                r.coordinates.internal_rad.to_degrees()
            }),
            coordinate("medial", "medial (mm)", &|r| r.coordinates.medial_mm),
            coordinate("anterior", "anterior (mm)", &|r| r.coordinates.anterior_mm),
            coordinate("proximal", "proximal (mm)", &|r| r.coordinates.proximal_mm),
            Plot {
                title: "where the femur bears on each plateau".into(),
                x_label: "femur rotation (deg)".into(),
                y_label: "centre of pressure, anterior (mm, TibCS)".into(),
                series: ["medial", "lateral"]
                    .into_iter()
                    .enumerate()
                    .map(|(side, name)| Series {
                        name: name.into(),
                        points: rows
                            .iter()
                            .filter_map(|r| {
                                flexion::tibiofemoral_contact_points(system, r)[side]
                                    .map(|p| (x(r), p[0]))
                            })
                            .collect(),
                        highlight: true,
                    })
                    .collect(),
            },
        ],
        3,
        (520, 380),
    );
    let structures: Vec<Vec<(String, f64)>> = rows
        .iter()
        .map(|r| flexion::structure_forces(system, &r.evaluation))
        .collect();
    let highlighted = ["ACL", "PCL", "LCL", "sMCL_Prox", "POL"];
    let ligaments = plots::render(
        &[Plot {
            title: "ligament forces (resultant per structure)".into(),
            x_label: "femur rotation (deg)".into(),
            y_label: "force (N)".into(),
            series: structures[0]
                .iter()
                .enumerate()
                .map(|(k, (name, _))| Series {
                    name: if name == "sMCL_Prox" {
                        "sMCL".into()
                    } else {
                        name.clone()
                    },
                    points: rows
                        .iter()
                        .zip(&structures)
                        .map(|(r, s)| (x(r), s[k].1))
                        .collect(),
                    highlight: highlighted.contains(&name.as_str()),
                })
                .collect(),
        }],
        1,
        (900, 560),
    );
    let groups: Vec<Vec<(&str, f64)>> = rows
        .iter()
        .map(|r| flexion::contact_groups(system, &r.evaluation))
        .collect();
    let contacts = plots::render(
        &[Plot {
            title: "contact forces".into(),
            x_label: "femur rotation (deg)".into(),
            y_label: "force (N)".into(),
            series: groups[0]
                .iter()
                .enumerate()
                .map(|(k, (name, _))| Series {
                    name: name.trim_end_matches("_N").replace('_', " "),
                    points: rows
                        .iter()
                        .zip(&groups)
                        .map(|(r, g)| (x(r), g[k].1))
                        .collect(),
                    highlight: !name.starts_with("bone") && !name.starts_with("meniscus_femur"),
                })
                .collect(),
        }],
        1,
        (900, 560),
    );
    let names: Vec<String> = calibration.groups.iter().map(|g| g.group.clone()).collect();
    let calibration_plot = plots::bars(
        "slack-length calibration at full extension",
        "group force (N)",
        &names,
        &[
            (
                "target",
                calibration.groups.iter().map(|g| g.target_n).collect(),
            ),
            (
                "achieved",
                calibration.groups.iter().map(|g| g.achieved_n).collect(),
            ),
        ],
        (900, 480),
    );
    let mut in_bone = vec![level_line("tolerance", tolerance_mm, rows)];
    for (f, fibre) in system.model.fibres.iter().enumerate() {
        let points: Vec<(f64, f64)> = rows
            .iter()
            .zip(&bone_depths.by_row)
            .map(|(r, d)| (x(r), d[f].0))
            .collect();
        if points.iter().any(|p| p.1 > tolerance_mm) {
            in_bone.push(Series {
                name: fibre.name.clone(),
                points,
                highlight: true,
            });
        }
    }
    let in_bone = plots::render(
        &[Plot {
            title: "fibres inside bone (straight lines deeper than the tolerance)".into(),
            x_label: "femur rotation (deg)".into(),
            y_label: "depth in bone (mm)".into(),
            series: in_bone,
        }],
        1,
        (900, 560),
    );
    let convergence = convergence_plot(rows, statics);
    let strains = fibre_strain_plot(system, rows);
    for (name, picture) in [
        ("kinematics", kinematics),
        ("ligament_forces", ligaments),
        ("contact_forces", contacts),
        ("calibration", calibration_plot),
        ("fibres_in_bone", in_bone),
        ("convergence", convergence),
        ("fibre_strains", strains),
    ] {
        super::write_picture(&out_dir.join(format!("plots/{name}{suffix}")), &picture)?;
    }
    Ok(())
}

/// The rows at extension, every `step_deg` of the femur's rotation and the last.
fn rows_every(rows: &[FlexionRow], step_deg: f64) -> Vec<usize> {
    let last = rows.len().saturating_sub(1);
    let mut picked: Vec<usize> = (0..rows.len())
        .filter(|&i| {
            let steps = rows[i].flexion_deg / step_deg;
            (steps - steps.round()).abs() < 1e-9 && i != last
        })
        .collect();
    picked.push(last);
    picked.dedup();
    picked
}

/// `plots/knee_poses.png` (the model at extension, every 30° and the last angle, a column
/// each) and `plots/knee_flexion.gif` (every 5°, a frame each, 0.15 s a frame).
fn knee_pictures(
    system: &System,
    geometry: &ModelGeometry,
    rows: &[FlexionRow],
) -> (RgbImage, Vec<u8>) {
    let normals: std::collections::BTreeMap<&str, Vec<Vector3<f64>>> = geometry
        .parts
        .iter()
        .map(|(name, mesh)| (name.as_str(), render::vertex_normals(mesh)))
        .collect();
    let views = |step_deg| {
        let picked = rows_every(rows, step_deg);
        knee_pose_rows(system, geometry, &normals, rows, &picked)
    };
    let sheet = render::sheet(&views(30.0));
    let frames = render::frames(&views(5.0));
    (sheet, io::picture::gif(&frames, 150))
}

/// The model at `rows[picked]` in three views (see [`render`]): from the lateral side with the femur fixed (the tibia swinging back
/// under it), from the front with the tibia fixed (the condyles on the plateau, varus and
/// valgus), and the plateau from above with the femur hidden (the menisci on the tibial
/// cartilage, their attachments, and the medial and lateral tibiofemoral centres of pressure
/// with their paths over the whole sweep). Every fibre is drawn straight over the surfaces and
/// coloured by its tension. Each panel names the femur's rotation and the Grood–Suntay flexion,
/// varus and internal rotation there. The femur is seen along FemCS (from lateral, +Y), the
/// tibia along TibCS (from anterior, s·Z with s of the Grood–Suntay table, and from proximal,
/// −X), proximal or anterior up.
fn knee_pose_rows<'a>(
    system: &System,
    geometry: &'a ModelGeometry,
    normals: &'a std::collections::BTreeMap<&str, Vec<Vector3<f64>>>,
    rows: &[FlexionRow],
    picked: &[usize],
) -> Vec<render::Row<'a>> {
    let model = &system.model;
    let body_of = |kind: fn(&BodyKind) -> bool| {
        model
            .bodies
            .iter()
            .position(|b| kind(&b.kind))
            .expect("a model has a femur and a tibia")
    };
    let femur = body_of(|k| matches!(k, BodyKind::Femur));
    let tibia = body_of(|k| matches!(k, BodyKind::Tibia));
    // The femur's views along FemCS, the tibia's along TibCS (its axes in the tibia's body
    // frame, FemCS at extension): anterior s·Z, proximal −X.
    let s = side_sign(model.side);
    let tibcs = model.joints.femcs_from_tibcs().rotation;
    let (tibial_anterior, tibial_proximal) = (tibcs * (s * Vector3::z()), tibcs * -Vector3::x());
    struct SheetView {
        title: &'static str,
        frame: usize,
        view: render::View,
        /// The plateau view: no femur, the fibres not attached to it, the centres of pressure.
        plateau: bool,
    }
    let views = [
        SheetView {
            title: "lateral view, femur fixed",
            frame: femur,
            view: render::View {
                toward_viewer: Vector3::y(),
                up: -Vector3::x(),
            },
            plateau: false,
        },
        SheetView {
            title: "front view, tibia fixed",
            frame: tibia,
            view: render::View {
                toward_viewer: tibial_anterior,
                up: tibial_proximal,
            },
            plateau: false,
        },
        SheetView {
            title: "plateau from above, femur hidden",
            frame: tibia,
            view: render::View {
                toward_viewer: tibial_proximal,
                up: tibial_anterior,
            },
            plateau: true,
        },
    ];
    let on_femur = |fibre: usize| {
        model.fibres[fibre]
            .ends
            .iter()
            .any(|e| e.body == model.bodies[femur].name)
    };
    const TRACK_COLOURS: [Rgb<u8>; 2] = [Rgb([20, 40, 140]), Rgb([200, 0, 160])];
    // Each plateau's centre of pressure at every row, in the tibia's frame.
    let centres: Vec<[Option<nalgebra::Point3<f64>>; 2]> = rows
        .iter()
        .map(|row| {
            let tibia_from_world = system.poses(&row.configuration)[tibia].inverse();
            flexion::tibiofemoral_centres(system, row).map(|c| c.map(|c| tibia_from_world * c))
        })
        .collect();
    let scene = |i: usize, v: &SheetView| {
        let row = &rows[i];
        let poses = system.poses(&row.configuration);
        let scene_from_world = poses[v.frame].inverse();
        let solids = model
            .bodies
            .iter()
            .enumerate()
            .filter(|&(b, _)| !(v.plateau && b == femur))
            .flat_map(|(b, body)| {
                let scene_from_body = scene_from_world * poses[b];
                body.parts.iter().filter_map(move |part| {
                    let mesh = geometry.parts.get(&part.name)?;
                    let normals = normals.get(part.name.as_str())?;
                    let (colour, in_window) = match body.kind {
                        BodyKind::MeniscusWedge { .. } => (Rgb([100, 175, 100]), true),
                        BodyKind::SmclSphere { .. } => (Rgb([180, 110, 180]), false),
                        _ if part.name.contains("cartilage") => (Rgb([110, 160, 215]), true),
                        _ => (Rgb([222, 210, 180]), false),
                    };
                    Some(render::Solid {
                        mesh,
                        normals,
                        scene_from_mesh: scene_from_body,
                        colour,
                        in_window,
                    })
                })
            })
            .collect();
        let fibres = system
            .fibre_ends(&row.configuration)
            .iter()
            .zip(&row.evaluation.fibre_tension_n)
            .enumerate()
            .filter(|&(f, _)| !(v.plateau && on_femur(f)))
            .map(|(_, (ends, &tension_n))| render::Fibre {
                ends: ends.map(|p| scene_from_world * p),
                tension_n,
            })
            .collect();
        let tracks = match v.plateau {
            false => vec![],
            true => (0..2)
                .map(|side| render::Track {
                    label: ["medial centre of pressure", "lateral"][side].into(),
                    path: centres.iter().filter_map(|c| c[side]).collect(),
                    now: centres[i][side],
                    colour: TRACK_COLOURS[side],
                })
                .collect(),
        };
        let c = &row.coordinates;
        render::Scene {
            solids,
            fibres,
            tracks,
            caption: vec![
                format!("femur {:.0}°", row.flexion_deg),
                format!(
                    "flexion {:.1}°, varus {:.1}°",
                    c.flexion_rad.to_degrees(),
                    c.varus_rad.to_degrees()
                ),
                format!("internal {:.1}°", c.internal_rad.to_degrees()),
            ],
        }
    };
    views
        .iter()
        .map(|v| render::Row {
            title: v.title.into(),
            view: v.view,
            scenes: picked.iter().map(|&i| scene(i, v)).collect(),
        })
        .collect()
}

/// The panels of `plots/fibre_strains`: a title and the structures drawn in it — every
/// structure of the catalogue in one (tested).
const STRAIN_PANELS: [(&str, &[&str]); 6] = [
    ("ACL", &["ACL"]),
    ("PCL", &["PCL"]),
    ("sMCL and POL", &["sMCL_Prox", "sMCL_Dist", "POL"]),
    ("LCL, FFL and ALL", &["LCL", "FFL", "ALL"]),
    ("OPL and posterior capsule", &["OPL", "PMC", "PLC"]),
    (
        "meniscal horns and coronaries",
        &["MM_horn", "MM_coronary", "LM_horn", "LM_coronary"],
    ),
];

/// Every fibre's strain l / l0 − 1 (%) against the femur's rotation, by structure
/// ([`STRAIN_PANELS`]): a fibre pulls above the zero line.
fn fibre_strain_plot(system: &System, rows: &[FlexionRow]) -> Picture {
    let panel = |title: &str, structures: &[&str]| {
        let mut series = vec![level_line("slack length", 0.0, rows)];
        for (f, fibre) in system.model.fibres.iter().enumerate() {
            if structures.contains(&fibre.structure.as_str()) {
                series.push(Series {
                    name: fibre.name.clone(),
                    points: rows
                        .iter()
                        .map(|r| {
                            let strain =
                                r.evaluation.fibre_length_mm[f] / fibre.slack_length_mm - 1.0;
                            (r.flexion_deg, 100.0 * strain)
                        })
                        .collect(),
                    highlight: true,
                });
            }
        }
        let resected = structures
            .iter()
            .all(|s| system.model.resected_structures.iter().any(|r| r == s));
        Plot {
            title: if resected {
                format!("{title} (resected)")
            } else {
                title.to_string()
            },
            x_label: "femur rotation (deg)".into(),
            y_label: "strain (% of slack length)".into(),
            series,
        }
    };
    let panels: Vec<Plot> = STRAIN_PANELS
        .iter()
        .map(|(title, structures)| panel(title, structures))
        .collect();
    plots::render(&panels, 3, (520, 380))
}

/// How each output angle was reached: its residuals against the tolerances (1 = at the
/// tolerance; up to the noise floor a solution is accepted only as noise-limited), the system
/// evaluations it cost (failed attempts included) and the smallest increment on the way.
fn convergence_plot(rows: &[FlexionRow], statics: &StaticsOptions) -> Picture {
    let curve = |name: &str, f: &dyn Fn(&FlexionRow) -> f64| Series {
        name: name.into(),
        points: rows.iter().map(|r| (r.flexion_deg, f(r))).collect(),
        highlight: true,
    };
    let panel = |title: &str, y_label: &str, series: Vec<Series>| Plot {
        title: title.into(),
        x_label: "femur rotation (deg)".into(),
        y_label: y_label.into(),
        series,
    };
    plots::render(
        &[
            panel(
                "residual at each output angle",
                "largest residual / tolerance",
                vec![
                    level_line("tolerance", 1.0, rows),
                    level_line("noise floor", statics.noise_floor_factor, rows),
                    curve("force", &|r| r.force_residual_n / statics.force_tolerance_n),
                    curve("moment", &|r| {
                        r.moment_residual_n_mm / statics.moment_tolerance_n_mm
                    }),
                ],
            ),
            panel(
                "cost of reaching each output angle",
                "system evaluations",
                vec![curve("evaluations", &|r| r.evaluations as f64)],
            ),
            panel(
                "smallest increment on the way",
                "increment (deg)",
                vec![curve("increment", &|r| r.increment_deg)],
            ),
        ],
        3,
        (520, 380),
    )
}

fn write_text(path: &Path, text: &str) -> Result<(), Error> {
    io::atomic::write_bytes(path, text.as_bytes()).map_err(output(path))
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), Error> {
    io::atomic::write_bytes(
        path,
        &serde_json::to_vec_pretty(value).expect("results serialise"),
    )
    .map_err(output(path))
}

fn slack_lengths_csv(system: &System, extension: &[f64], slack: &[f64]) -> String {
    let mut s = String::from("fiber,structure,l_e_mm,l0_mm,percent_of_le\n");
    for (i, f) in system.model.fibres.iter().enumerate() {
        let _ = writeln!(
            s,
            "{},{},{:.6},{:.6},{:.4}",
            f.name,
            f.structure,
            extension[i],
            slack[i],
            100.0 * slack[i] / extension[i]
        );
    }
    s
}

/// `poses.csv`: per output angle the time (s, flexing at `rate_deg_per_s`) and every body's
/// pose, world ← body as a 4×4 row by row (mm; both frames FemCS at extension, in which the
/// meshes of `model/` are given) — the table `kneeprep kinematics` reads, and with those
/// meshes enough to animate the run.
fn poses_csv(system: &System, rows: &[FlexionRow], rate_deg_per_s: f64) -> String {
    let mut s = String::from("time");
    for body in &system.model.bodies {
        for (i, j) in (1..=4).flat_map(|i| (1..=4).map(move |j| (i, j))) {
            let _ = write!(s, ",{}_T{i}{j}", body.name);
        }
    }
    s.push('\n');
    for r in rows {
        let _ = write!(s, "{:.6}", r.flexion_deg / rate_deg_per_s);
        for pose in system.poses(&r.configuration) {
            let m = pose.to_homogeneous();
            for i in 0..4 {
                for j in 0..4 {
                    let _ = write!(s, ",{:.9}", m[(i, j)]);
                }
            }
        }
        s.push('\n');
    }
    s
}

fn kinematics_csv(rows: &[FlexionRow]) -> String {
    let mut s = String::from(
        "flexion_deg,varus_deg,internal_deg,medial_mm,anterior_mm,proximal_mm,femur_rotation_deg\n",
    );
    for r in rows {
        let k = &r.coordinates;
        let _ = writeln!(
            s,
            "{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{}",
            k.flexion_rad.to_degrees(),
            k.varus_rad.to_degrees(),
            k.internal_rad.to_degrees(),
            k.medial_mm,
            k.anterior_mm,
            k.proximal_mm,
            r.flexion_deg
        );
    }
    s
}

fn ligament_csv(system: &System, rows: &[FlexionRow]) -> String {
    let names: Vec<String> = flexion::structure_forces(system, &rows[0].evaluation)
        .into_iter()
        .map(|(n, _)| n)
        .collect();
    // The sMCL's column is its proximal part's, or the distal one's with the proximal resected.
    let smcl = ["sMCL_Prox", "sMCL_Dist"]
        .into_iter()
        .find_map(|part| names.iter().position(|n| n == part));
    let mut s = String::from("flexion_deg");
    if smcl.is_some() {
        s.push_str(",sMCL_N");
    }
    for n in &names {
        let _ = write!(s, ",{n}_N");
    }
    s.push('\n');
    for r in rows {
        let forces = flexion::structure_forces(system, &r.evaluation);
        let _ = write!(s, "{}", r.flexion_deg);
        if let Some(k) = smcl {
            let _ = write!(s, ",{:.6}", forces[k].1);
        }
        for (_, f) in forces {
            let _ = write!(s, ",{f:.6}");
        }
        s.push('\n');
    }
    s
}

/// One column per fibre, `<fibre>_<unit>`, of `value` (a row's per-fibre quantity).
fn fibre_csv(
    system: &System,
    rows: &[FlexionRow],
    unit: &str,
    value: impl Fn(&FlexionRow) -> &[f64],
) -> String {
    let mut s = String::from("flexion_deg");
    for f in &system.model.fibres {
        let _ = write!(s, ",{}_{unit}", f.name);
    }
    s.push('\n');
    for r in rows {
        let _ = write!(s, "{}", r.flexion_deg);
        for v in value(r) {
            let _ = write!(s, ",{v:.6}");
        }
        s.push('\n');
    }
    s
}

fn contact_csv(system: &System, rows: &[FlexionRow]) -> String {
    let mut s = String::from("flexion_deg");
    for (n, _) in flexion::contact_groups(system, &rows[0].evaluation) {
        let _ = write!(s, ",{n}");
    }
    s.push('\n');
    for r in rows {
        let _ = write!(s, "{}", r.flexion_deg);
        for (_, f) in flexion::contact_groups(system, &r.evaluation) {
            let _ = write!(s, ",{f:.6}");
        }
        s.push('\n');
    }
    s
}

fn contact_points_csv(system: &System, rows: &[FlexionRow]) -> String {
    let mut s = String::from(
        "flexion_deg,medial_anterior_mm,medial_lateral_mm,lateral_anterior_mm,lateral_lateral_mm\n",
    );
    for r in rows {
        let _ = write!(s, "{}", r.flexion_deg);
        for point in flexion::tibiofemoral_contact_points(system, r) {
            match point {
                Some([ap, ml]) => {
                    let _ = write!(s, ",{ap:.6},{ml:.6}");
                }
                None => s.push_str(",,"),
            }
        }
        s.push('\n');
    }
    s
}

fn convergence_csv(rows: &[FlexionRow]) -> String {
    let mut s = String::from(
        "flexion_deg,force_residual_n,moment_residual_n_mm,iterations,evaluations,increment_deg,last_newton_step,noise_limited,retried_steps,last_retried\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{},{:.6},{:.6},{},{},{},{:.3e},{},{},\"{}\"",
            r.flexion_deg,
            r.force_residual_n,
            r.moment_residual_n_mm,
            r.iterations,
            r.evaluations,
            r.increment_deg,
            r.last_step,
            r.noise_limited,
            r.retried.len(),
            r.retried
                .last()
                .map_or(String::new(), retried_step)
                .replace('"', "'")
        );
    }
    s
}

/// A retried step in a sentence: where, at what increment, the coordinate with the largest
/// residual and the largest forces then.
fn retried_step(e: &flexion::FlexionError) -> String {
    format!(
        "at {:.4}° in {:.4}°: {:.3} N, {:.3} N·mm, largest at {}; largest forces {}",
        e.angle_deg,
        e.increment_deg,
        e.force_residual_n,
        e.moment_residual_n_mm,
        e.worst,
        e.dominant.join("; ")
    )
}

#[cfg(test)]
mod tests {
    use super::{checks_summary, stop_hint, STRAIN_PANELS};
    use crate::model::ligaments::FIBRES;
    use crate::simulate::options::{Method, SimulateOptions};

    #[test]
    fn a_stopped_sweep_suggests_damping_dynamics_or_smaller_steps() {
        let options = SimulateOptions::default();
        let hint = stop_hint(&options);
        assert!(
            hint.contains("wedge_damping_n_s_per_mm, 3 now") && hint.contains("\"dynamic\""),
            "{hint}"
        );
        let dynamic = SimulateOptions {
            method: Method::Dynamic,
            ..options
        };
        let hint = stop_hint(&dynamic);
        assert!(hint.contains("max_halvings, 6 now"), "{hint}");
        assert!(hint.ends_with("without rebuilding it"), "{hint}");
    }

    #[test]
    fn the_terminal_names_each_check_not_met() {
        let check = |name: &str, met: bool| crate::simulate::sanity::Check {
            check: name.into(),
            expected: "rises".into(),
            measured: "-10.5°".into(),
            met,
        };
        assert_eq!(
            checks_summary(&[check("PCL force", true)]),
            "physiological checks: 1 of 1 met (sanity.json)"
        );
        assert_eq!(
            checks_summary(&[check("PCL force", true), check("rotation", false)]),
            "physiological checks: 1 of 2 met (sanity.json); not met:\n  rotation: -10.5° \
             (expected rises)"
        );
    }

    #[test]
    fn every_structure_has_a_strain_panel() {
        for f in &FIBRES {
            let panels = STRAIN_PANELS
                .iter()
                .filter(|(_, structures)| structures.contains(&f.structure))
                .count();
            assert_eq!(panels, 1, "{} ({})", f.name, f.structure);
        }
    }
}
