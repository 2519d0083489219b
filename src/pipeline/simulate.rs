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
//!   system spent reaching it (failed attempts included), smallest increment (empty at
//!   extension, which is settled, not stepped to), the last
//!   Newton update's Euclidean norm (mm and rad together) and `noise_limited`: the solution
//!   was accepted at the contact force's granularity (or, dynamic method, a step of the
//!   smallest allowed size exceeded the error tolerance on the way to it), `retried_steps`
//!   and `last_retried`: how many steps on the way did not converge and were retried at half
//!   the increment, and the last one's angle, increment, residual, its largest coordinate,
//!   the largest forces and the full Newton step's length (quoted); drawn as
//!   `plots/convergence.png`;
//! - `contact_points.csv`: where the femur bears on each plateau, the medial and lateral
//!   tibiofemoral centres of pressure in TibCS (`medial_anterior_mm,medial_lateral_mm,…`,
//!   anterior positive on either side; empty while a plateau carries no force);
//! - `meniscus_positions.csv`: where each meniscus sits on its plateau, the centre of mass of
//!   its wedges in TibCS, in the same columns (empty for a knee without that meniscus);
//! - `poses.csv`: `time` (s) and every body's pose as `<body>_T11 … <body>_T44` (mm);
//! - `sanity.json`: the physiological checks of the run, judged and measured
//!   ([`sanity::Sanity`]), and the lines the femur turned about on the tibia
//!   ([`flexion::FlexionAxis`]);
//! - `plots/`: the CSVs drawn (PNG and SVG), and `knee_poses.png`, the model in its poses
//!   (see [`crate::report::render::sheet`]).
//!
//! A calibration that misses a target stops the run (after `calibration.json` is written)
//! unless `--allow-uncalibrated`, which marks every output file's name with `_uncalibrated`.

use std::path::Path;

use serde::Serialize;

use crate::config::Pipeline;
use crate::error::{output, Error};
use crate::io;
use crate::model::{KneeModel, ModelGeometry};
use crate::progress::Ui;
use crate::report::{knee_poses, simulation_plots, simulation_tables as tables};
use crate::simulate::assessment::{self, Assessment};
use crate::simulate::calibration::{self, Calibration};
use crate::simulate::flexion::{self, FlexionRow};
use crate::simulate::sanity::{self, Sanity};
use crate::simulate::system::System;
use crate::simulate::through_bone;
use crate::simulate::{dynamics, options::Method};

/// `kneeprep simulate`: the simulation of a model `kneeprep all` wrote into `run_dir`
/// (`model.json` and its `model/` meshes, read as they are there, edited or not) with the
/// `[simulate]` options and `[model]`'s through-bone check of the pipeline file at
/// `pipeline_path`; the outputs go into `out_dir`, and when that is another directory, the
/// pipeline as run (`resolved.toml`) too. `simulation_inputs.json` there names what was
/// simulated: `model.json`, the pipeline file and every mesh of `model/`, each with its size
/// and SHA-256 as read (roles `model`, `pipeline`, `mesh:<part>`).
pub fn run_saved(
    run_dir: &Path,
    pipeline_path: &Path,
    out_dir: &Path,
    allow_uncalibrated: bool,
    ui: &Ui,
) -> Result<SimulationRun, Error> {
    // Each input read once: what is simulated is what its digest describes.
    let model_path = run_dir.join("model.json");
    let model_bytes = super::model::read_bytes(&model_path)?;
    let model = super::model::parse(&model_path, &model_bytes)?;
    let mut mesh_inputs = vec![];
    let geometry = super::model::read_geometry(&model, run_dir, |part, path, bytes| {
        mesh_inputs.push(io::digest::of_bytes(&format!("mesh:{part}"), path, bytes));
    })?;
    let pipeline_text = Pipeline::read_text(pipeline_path)?;
    let pipeline = &Pipeline::from_text(pipeline_path, &pipeline_text)?;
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
    let inputs: Vec<io::digest::InputFile> = [
        io::digest::of_bytes("model", &model_path, &model_bytes),
        io::digest::of_bytes("pipeline", pipeline_path, pipeline_text.as_bytes()),
    ]
    .into_iter()
    .chain(mesh_inputs)
    .collect();
    write_json(
        &out_dir.join("simulation_inputs.json"),
        &serde_json::json!({ "inputs": inputs }),
    )?;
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
    #[error("slack-length calibration missed its targets within ±{bound} % ({groups}); see calibration_uncalibrated.json, or pass --allow-uncalibrated")]
    Uncalibrated { bound: f64, groups: String },
    #[error("{source}{hint}")]
    Flexion {
        /// Boxed: it names the angle, the residuals and the forces, and would make every
        /// `Result` of the crate as large.
        source: Box<flexion::FlexionError>,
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
    through_bone::insertions_on_their_surfaces(
        &system,
        geometry,
        pipeline.model.max_insertion_distance_mm,
    )
    .map_err(|m| Error::Simulation(SimulationError::Model(m)))?;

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
        &tables::slack_lengths(&system, &extension, &calibration.slack_lengths_mm),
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
        let hint = stop_hint(options, &source);
        Error::Simulation(SimulationError::Flexion {
            source: Box::new(source),
            hint,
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
        let reached = match r.increment_deg {
            Some(d) => format!("smallest increment {d}°"),
            None => "settled at extension".into(),
        };
        ui.detail(&format!(
            "flexion {:>5.1}°: {} iterations, residual {:.3} N / {:.3} N·mm, {reached}",
            r.flexion_deg, r.iterations, r.force_residual_n, r.moment_residual_n_mm
        ));
    }

    let file = |name: &str| out_dir.join(format!("{name}{suffix}.csv"));
    write_text(&file("kinematics"), &tables::kinematics(&rows))?;
    write_text(
        &file("ligament_forces"),
        &tables::ligament_forces(&system, &rows),
    )?;
    write_text(
        &file("fiber_forces"),
        &tables::per_fibre(&system, &rows, "N", |r| &r.evaluation.fibre_tension_n),
    )?;
    write_text(
        &file("fiber_lengths"),
        &tables::per_fibre(&system, &rows, "mm", |r| &r.evaluation.fibre_length_mm),
    )?;
    write_text(
        &file("contact_forces"),
        &tables::contact_forces(&system, &rows),
    )?;
    write_text(&file("convergence"), &tables::convergence(&rows))?;
    write_text(
        &file("contact_points"),
        &tables::contact_points(&system, &rows),
    )?;
    write_text(
        &file("meniscus_positions"),
        &tables::meniscus_positions(&system, &rows),
    )?;
    write_text(
        &file("poses"),
        &tables::poses(&system, &rows, options.rate_deg_per_s),
    )?;
    for (name, picture) in simulation_plots::pictures(
        &system,
        &rows,
        &calibration,
        (&bone_depths, pipeline.model.through_bone_tolerance_mm),
        &options.statics,
    ) {
        super::write_picture(&out_dir.join(format!("plots/{name}{suffix}")), &picture)?;
    }
    let (sheet, frames) = knee_poses::pictures(&system, geometry, &rows);
    let poses_png = out_dir.join(format!("plots/knee_poses{suffix}.png"));
    io::atomic::write_bytes(&poses_png, &io::picture::png(&sheet)).map_err(output(&poses_png))?;
    // 0.15 s a frame.
    let animation = io::picture::gif(&frames, 150);
    let flexion_gif = out_dir.join(format!("plots/knee_flexion{suffix}.gif"));
    io::atomic::write_bytes(&flexion_gif, &animation).map_err(output(&flexion_gif))?;
    timings_s.push(lap("outputs and pictures"));
    let sanity_json = format!("sanity{suffix}.json");
    write_json(&out_dir.join(&sanity_json), &sanity)?;
    if let Some(summary) = retried_summary(&rows) {
        ui.note(&summary);
    }
    ui.note(&checks_summary(
        &sanity.checks,
        &sanity.not_assessed,
        &sanity_json,
    ));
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

/// The physiological checks in a line or three for the terminal: how many were met (written
/// to `file`), what each one not met measured, and which the sweep could not decide.
fn checks_summary(checks: &[sanity::Check], not_assessed: &[String], file: &str) -> String {
    let missed: Vec<String> = checks
        .iter()
        .filter(|c| !c.met)
        .map(|c| format!("  {}: {} (expected {})", c.check, c.measured, c.expected))
        .collect();
    let met = checks.len() - missed.len();
    let mut line = format!(
        "physiological checks: {met} of {} met ({file})",
        checks.len()
    );
    if !missed.is_empty() {
        line.push_str("; not met:\n");
        line.push_str(&missed.join("\n"));
    }
    if !not_assessed.is_empty() {
        line.push_str("\n  not assessed: ");
        line.push_str(&not_assessed.join("; "));
    }
    line
}

/// What to try when a sweep stops, for its error message, from the full Newton step there
/// (`newton_step_mm`). Short ([`flexion::SHORT_STEP_MM`]), an equilibrium lies that near, and a
/// larger noise floor accepts the point (marked noise-limited). The method's own suggestion
/// follows in either case: a quasi-static sweep's, more damping of the wedges or integrating
/// the motion (on lenhart2015 through the condyle spheres, a damping of 6 N·s/mm carries the
/// sweep past the stop at 119.9° with 3); an integration's, a smaller smallest step (on
/// lenhart2015 with the PCL resected, which stopped at 4.4° quasi-statically and at 5.8° with 6
/// halvings, 10 carried it to 130°). A stop in the settle at extension, before any step, gets
/// neither: both methods settle alike, without the wedges' damping.
fn stop_hint(
    options: &crate::simulate::options::SimulateOptions,
    stop: &flexion::FlexionError,
) -> String {
    let noise_floor = if flexion::is_short(stop.newton_step_mm) {
        format!(
            ". A larger noise floor ([simulate.statics] noise_floor_factor, {} now) accepts \
             such a point, marked noise_limited in convergence.csv",
            options.statics.noise_floor_factor
        )
    } else {
        String::new()
    };
    let suggestion = match options.method {
        _ if stop.increment_deg.is_none() => ". Both methods settle the knee at extension \
            alike, without the wedges' damping, so neither more damping nor another method \
            changes this step"
            .to_string(),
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
        "{noise_floor}{suggestion}; `kneeprep simulate RUN --pipeline P.toml --out DIR` tries \
         other [simulate] options on the model in RUN, without rebuilding it"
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

#[cfg(test)]
mod tests {
    use super::{checks_summary, stop_hint};
    use crate::simulate::flexion::FlexionError;
    use crate::simulate::options::{Method, SimulateOptions};

    /// A stop at 116.5° in the smallest step, its full Newton step `newton_step_mm` long, or
    /// with `increment_deg` `None` in the settle at extension.
    fn stop(newton_step_mm: Option<f64>, increment_deg: Option<f64>) -> FlexionError {
        FlexionError {
            angle_deg: 116.547,
            worst: "tibia rotation about Z (-16.178)".into(),
            force_residual_n: 0.543,
            moment_residual_n_mm: 16.178,
            increment_deg,
            dominant: vec!["medial_tibiofemoral 214.1 N".into()],
            newton_step_mm,
        }
    }

    #[test]
    fn a_stopped_sweep_suggests_damping_dynamics_or_smaller_steps() {
        let options = SimulateOptions::default();
        let stopped = |options: &SimulateOptions, newton_step_mm| {
            stop_hint(options, &stop(newton_step_mm, Some(0.015625)))
        };
        let hint = stopped(&options, Some(0.2));
        assert!(
            hint.contains("wedge_damping_n_s_per_mm, 3 now") && hint.contains("\"dynamic\""),
            "{hint}"
        );
        let dynamic = SimulateOptions {
            method: Method::Dynamic,
            ..options.clone()
        };
        let hint = stopped(&dynamic, None);
        assert!(hint.contains("max_halvings, 6 now"), "{hint}");
        assert!(hint.ends_with("without rebuilding it"), "{hint}");
        assert!(!hint.contains("noise_floor_factor"), "{hint}");
        // Stopped with an equilibrium 0.0003 mm away: the noise floor first.
        let hint = stopped(&options, Some(0.0003));
        assert!(
            hint.starts_with(
                ". A larger noise floor ([simulate.statics] noise_floor_factor, 10 now)"
            ) && hint.contains("wedge_damping_n_s_per_mm, 3 now"),
            "{hint}"
        );
        let hint = stopped(&dynamic, Some(0.0003));
        assert!(
            hint.contains("noise_floor_factor") && hint.contains("max_halvings"),
            "{hint}"
        );
        // The settle at extension is the same in both methods and has no damping.
        for options in [&options, &dynamic] {
            let hint = stop_hint(options, &stop(Some(0.2), None));
            assert!(
                hint.starts_with(". Both methods settle the knee at extension alike")
                    && !hint.contains("wedge_damping_n_s_per_mm")
                    && !hint.contains("max_halvings")
                    && hint.ends_with("without rebuilding it"),
                "{hint}"
            );
        }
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
            checks_summary(&[check("PCL force", true)], &[], "sanity.json"),
            "physiological checks: 1 of 1 met (sanity.json)"
        );
        assert_eq!(
            checks_summary(
                &[check("PCL force", true), check("rotation", false)],
                &["capsule: the sweep ends at 10°".into()],
                "sanity_uncalibrated.json"
            ),
            "physiological checks: 1 of 2 met (sanity_uncalibrated.json); not met:\n  rotation: \
             -10.5° (expected rises)\n  not assessed: capsule: the sweep ends at 10°"
        );
    }
}
