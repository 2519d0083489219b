use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand};

use kneeprep::config::{Pipeline, Side};
use kneeprep::pipeline::report::Timings;
use kneeprep::pipeline::stale::{self, Stage};
use kneeprep::progress::Ui;
use kneeprep::{phantom, pipeline};

/// Knee MRI segmentations → simulation-ready multibody knee models.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    /// Print nothing on success: no progress, no notes, no summary (`nifti-info` still prints its answer).
    #[arg(long, global = true)]
    quiet: bool,
    /// Also log what each stage decided (landmarks, cuts, meniscus shifts, calibration,
    /// convergence).
    #[arg(long, global = true, conflicts_with = "quiet")]
    verbose: bool,
    /// Worker threads, at most four per core [default: one per core, or RAYON_NUM_THREADS].
    /// The results are the same, bit for bit, whatever the count.
    #[arg(long, global = true, value_parser = clap::value_parser!(u16).range(1..))]
    threads: Option<u16>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// NIfTI masks → one closed, wrapped surface per tissue (scanner mm).
    SegmentToMesh {
        /// The pipeline file (TOML).
        pipeline: PathBuf,
        /// Output directory [default: out/<specimen name>].
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The mesh stages, then the femoral and tibial coordinate systems; every mesh,
    /// landmark and insertion in FemCS.
    Coords {
        /// The pipeline file (TOML).
        pipeline: PathBuf,
        /// Output directory [default: out/<specimen name>].
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Every stage: meshes, frames, cutting and the knee model (`model.json`,
    /// `model_report.md`).
    All {
        /// The pipeline file (TOML).
        pipeline: PathBuf,
        /// Output directory [default: out/<specimen name>].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Then the contact assessment, the slack-length calibration and passive flexion.
        #[arg(long)]
        then_simulate: bool,
        /// Go on when the calibration misses a target (outputs marked `_uncalibrated`).
        #[arg(long, requires = "then_simulate")]
        allow_uncalibrated: bool,
    },
    /// Simulate a model that `kneeprep all` wrote — its `model.json` and `model/` as they are
    /// (edit them to try a change): the contact assessment, the slack-length calibration and
    /// passive flexion, with the run's `resolved.toml` options or another pipeline file's.
    Simulate {
        /// The run directory holding `model.json` and `model/`.
        run: PathBuf,
        /// Take `[simulate]` (and `[model]`'s through-bone check) from this pipeline file
        /// instead of the run's `resolved.toml`; needs an `--out` of its own.
        #[arg(long, requires = "out")]
        pipeline: Option<PathBuf>,
        /// Output directory [default: the run directory].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Go on when the calibration misses a target (outputs marked `_uncalibrated`).
        #[arg(long)]
        allow_uncalibrated: bool,
    },
    /// Overlay two kinematics tables (run directories or kinematics CSVs, e.g. a measured
    /// trial from `kneeprep kinematics`) and give the RMS difference per coordinate.
    ///
    /// The table whose flexion runs one way, as a run's does, is interpolated at the other's
    /// angles, so a measured trial that flexes and extends may be A or B. Two run directories
    /// also have their ligament forces and where their menisci sit compared; a table that
    /// one of them lacks (a run of an earlier version) is named as not compared.
    Compare {
        /// Run directory or kinematics CSV.
        a: PathBuf,
        /// Run directory or kinematics CSV.
        b: PathBuf,
        /// Where compare.png, compare.svg and compare.csv go (for two runs also
        /// compare_ligaments.* and compare_menisci.*).
        #[arg(long)]
        out: PathBuf,
    },
    /// Measured body poses (OpenSim .sto or CSV) → Grood–Suntay kinematics CSV, in the
    /// frames of a `coords` run.
    Kinematics {
        /// The pose table: `time` and `<body>_T11 … <body>_T44` per body.
        poses: PathBuf,
        /// `frames.json` from `kneeprep coords`.
        #[arg(long)]
        frames: PathBuf,
        /// JSON `{"<body>": 4×4 rows}`: each body's pose in that scan (body coordinates in the
        /// pose unit → scanner mm).
        #[arg(long)]
        bodies: PathBuf,
        /// The femur's body name in the pose table and in `--bodies` (`femur_distal_r` in
        /// an OpenSim JAM knee).
        #[arg(long)]
        femur_body: String,
        /// The tibia's body name, as `--femur-body` (`tibia_proximal_r`).
        #[arg(long)]
        tibia_body: String,
        /// Length unit of the pose table and the body coordinates.
        #[arg(long, value_enum, default_value = "m")]
        pose_unit: Unit,
        /// The kinematics CSV to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Print a NIfTI file's header, voxel → scanner transform and value range as JSON.
    NiftiInfo {
        /// A .nii, .nii.gz or .hdr file.
        file: PathBuf,
    },
    /// Generate a phantom knee specimen with known truth (labels, landmarks, truth.json,
    /// pipeline.toml).
    Phantom {
        #[arg(long)]
        out: PathBuf,
        #[arg(long, value_enum, default_value = "right")]
        side: SideArg,
        /// In-plane voxel size (mm); slices are 1.2 × thicker.
        #[arg(long, default_value_t = 0.6)]
        spacing_mm: f64,
        /// Tilt of the voxel grid about the scanner's R axis (deg).
        #[arg(long, default_value_t = 0.0)]
        oblique_deg: f64,
        /// 0: nominal sizes; other seeds vary each dimension within ±5 %.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Turn the specimen in the scanner by this angle (deg).
        #[arg(long, default_value_t = 0.0)]
        pose_deg: f64,
    },
    /// Generate the built-in demo specimen and run every stage on it (as `all
    /// --then-simulate`).
    Demo {
        /// Output directory; the specimen goes into <out>/specimen.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
        #[arg(long, value_enum, default_value = "right")]
        side: SideArg,
        /// Voxel size of the generated label map (mm).
        #[arg(long, default_value_t = 0.6)]
        spacing_mm: f64,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Unit {
    M,
    Mm,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum SideArg {
    Left,
    Right,
}

/// A phantom's voxel size must give a grid that is neither empty nor huge.
fn check_spacing(spacing_mm: f64) -> Result<(), kneeprep::Error> {
    if (0.2..=2.0).contains(&spacing_mm) {
        return Ok(());
    }
    Err(kneeprep::Error::Config(kneeprep::config::ConfigError {
        path: "--spacing-mm".into(),
        message: format!("{spacing_mm} mm, expected 0.2 to 2 mm"),
    }))
}

/// A phantom's turn must be a number of degrees: NaN would turn every point into NaN.
fn check_angle(flag: &str, degrees: f64) -> Result<(), kneeprep::Error> {
    if degrees.is_finite() {
        return Ok(());
    }
    Err(kneeprep::Error::Config(kneeprep::config::ConfigError {
        path: flag.into(),
        message: format!("{degrees} deg, expected a finite angle"),
    }))
}

/// Every input file `pipeline` names.
fn pipeline_inputs(pipeline: &Pipeline) -> Vec<PathBuf> {
    pipeline.input_files().into_iter().map(|(_, p)| p).collect()
}

/// [`stale::clear`], saying on `--verbose` what it removed.
fn clear_stale(
    out_dir: &Path,
    from: Stage,
    inputs: &[PathBuf],
    ui: &Ui,
) -> Result<(), kneeprep::Error> {
    let removed = stale::clear(out_dir, from, inputs)?;
    if !removed.is_empty() {
        ui.detail(&format!(
            "removed an earlier run's outputs from {}: {}",
            out_dir.display(),
            stale::summary(&removed)
        ));
    }
    Ok(())
}

/// `body`, which writes a run into `out_dir`; when it fails, `report.html` there shows the
/// error above what the run finished, and the `earlier` timings that made its model (best
/// effort: the error is what the command returns).
fn reporting_a_stop<T>(
    out_dir: &Path,
    earlier: &Timings,
    body: impl FnOnce() -> Result<T, kneeprep::Error>,
) -> Result<T, kneeprep::Error> {
    body().inspect_err(|e| {
        if out_dir.is_dir() {
            let _ = pipeline::report::write(out_dir, earlier, Some(&e.to_string()));
        }
    })
}

fn run(cli: Cli) -> Result<(), kneeprep::Error> {
    // Threads beyond the cores only share them: on 2 cores, 1024 threads took a phantom's
    // segment-to-mesh from 3.2 s to 59 s, and 65535 hung even `nifti-info`. Rayon's own
    // variable is held to the same bound when it is the one that sets the count.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let most = 4 * cores;
    let asked = match cli.threads {
        Some(threads) => Some(("--threads", usize::from(threads))),
        None => std::env::var("RAYON_NUM_THREADS")
            .ok()
            .and_then(|v| v.trim().parse::<usize>().ok())
            .map(|threads| ("RAYON_NUM_THREADS", threads)),
    };
    if let Some((source, threads)) = asked.filter(|(_, threads)| *threads > most) {
        return Err(kneeprep::Error::Config(kneeprep::config::ConfigError {
            path: source.into(),
            message: format!(
                "{threads} threads, expected 1 to {most} (four per core of the {cores} here)"
            ),
        }));
    }
    if let Some(threads) = cli.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads.into())
            .build_global()
            .map_err(|e| {
                kneeprep::Error::Config(kneeprep::config::ConfigError {
                    path: "--threads".into(),
                    message: format!("{threads} threads: {e}"),
                })
            })?;
    }
    let ui = Ui {
        quiet: cli.quiet,
        verbose: cli.verbose,
    };
    ui.detail(&format!("worker threads: {}", rayon::current_num_threads()));
    match cli.command {
        Command::SegmentToMesh {
            pipeline: path,
            out,
        } => {
            let pipeline = Pipeline::load(&path)?;
            let out_dir = pipeline::output_dir(&pipeline, out.as_deref());
            clear_stale(&out_dir, Stage::Meshes, &pipeline_inputs(&pipeline), &ui)?;
            let stage = reporting_a_stop(&out_dir, &Timings::default(), || {
                let files = kneeprep::io::digest::ReadFiles::read(&pipeline.input_files());
                pipeline::segment_to_mesh::run(&pipeline, &files, &out_dir, &ui)
            })?;
            pipeline::report::write(&out_dir, &Timings::default(), None)?;
            ui.note(&format!(
                "{} surfaces written to {}",
                stage.surfaces.len(),
                out_dir.join("meshes").display()
            ));
        }
        Command::Coords {
            pipeline: path,
            out,
        } => {
            let pipeline = Pipeline::load(&path)?;
            let out_dir = pipeline::output_dir(&pipeline, out.as_deref());
            clear_stale(&out_dir, Stage::Meshes, &pipeline_inputs(&pipeline), &ui)?;
            let started = Instant::now();
            reporting_a_stop(&out_dir, &Timings::default(), || {
                pipeline::coords::run(&pipeline, &path, &out_dir, &ui)
            })?;
            let timings = Timings {
                preparation_s: vec![(
                    "coords (all stages)".into(),
                    started.elapsed().as_secs_f64(),
                )],
                ..Default::default()
            };
            pipeline::report::write(&out_dir, &timings, None)?;
        }
        Command::All {
            pipeline: path,
            out,
            then_simulate,
            allow_uncalibrated,
        } => {
            let pipeline = Pipeline::load(&path)?;
            let out_dir = pipeline::output_dir(&pipeline, out.as_deref());
            clear_stale(&out_dir, Stage::Meshes, &pipeline_inputs(&pipeline), &ui)?;
            let simulate = then_simulate.then_some(allow_uncalibrated);
            let timings = reporting_a_stop(&out_dir, &Timings::default(), || {
                pipeline::every_stage(&pipeline, &path, &out_dir, simulate, &ui)
            })?;
            pipeline::report::write(&out_dir, &timings, None)?;
        }
        Command::Simulate {
            run,
            pipeline: other_pipeline,
            out,
            allow_uncalibrated,
        } => {
            let out_dir = out.unwrap_or_else(|| run.clone());
            let pipeline_path = match other_pipeline {
                Some(path) if pipeline::simulate::same_directory(&run, &out_dir) => {
                    return Err(kneeprep::Error::Config(kneeprep::config::ConfigError {
                        path: out_dir,
                        message: format!(
                            "--out is the run directory, expected another one: simulated with \
                             {}, its outputs would sit beside a resolved.toml they were not made \
                             with",
                            path.display()
                        ),
                    }));
                }
                Some(path) => path,
                None => run.join("resolved.toml"),
            };
            // Read before the run directory's earlier outputs are cleared.
            let earlier = Timings::of_the_model_in(&run);
            // Into the run directory only the simulation is redone; into another, whatever
            // an earlier run left there is another model's.
            if pipeline::simulate::same_directory(&run, &out_dir) {
                clear_stale(&out_dir, Stage::Simulation, &[], &ui)?;
            } else {
                let inputs = [
                    run.join("model.json"),
                    run.join("model"),
                    pipeline_path.clone(),
                ];
                clear_stale(&out_dir, Stage::Meshes, &inputs, &ui)?;
            }
            let sim = reporting_a_stop(&out_dir, &earlier, || {
                pipeline::simulate::run_saved(
                    &run,
                    &pipeline_path,
                    &out_dir,
                    allow_uncalibrated,
                    &ui,
                )
            })?;
            let timings = Timings {
                simulation_s: sim.timings_s,
                ..earlier
            };
            pipeline::report::write(&out_dir, &timings, None)?;
        }
        Command::Compare { a, b, out } => {
            let comparison = pipeline::compare::run(&a, &b, &out)?;
            for line in comparison.summary(&b) {
                ui.say(&line);
            }
        }
        Command::Kinematics {
            poses,
            frames,
            bodies,
            femur_body,
            tibia_body,
            pose_unit,
            out,
        } => {
            use kneeprep::pipeline::kinematics as k;
            let unit_mm = match pose_unit {
                Unit::M => 1000.0,
                Unit::Mm => 1.0,
            };
            let rows = kneeprep::io::poses::read(&poses)?;
            let (side, femur, tibia) = k::read_frames(&frames)?;
            let scan = k::read_scan_poses(&bodies, unit_mm)?;
            let coordinates = k::kinematics(
                &rows,
                &poses,
                (&femur_body, &tibia_body),
                unit_mm,
                &scan,
                (&femur, &tibia),
                side,
            )?;
            kneeprep::io::atomic::write_bytes(&out, k::csv(&coordinates).as_bytes())
                .map_err(kneeprep::error::output(&out))?;
            ui.note(&format!(
                "{} rows written to {}",
                coordinates.len(),
                out.display()
            ));
        }
        Command::NiftiInfo { file } => {
            let info = kneeprep::io::nifti::describe(&file)
                .map_err(kneeprep::io::segmentation::SegmentationError::from)?;
            println!(
                "{}",
                serde_json::to_string_pretty(&info).expect("info serialises")
            );
        }
        Command::Phantom {
            out,
            side,
            spacing_mm,
            oblique_deg,
            seed,
            pose_deg,
        } => {
            let side = match side {
                SideArg::Left => Side::Left,
                SideArg::Right => Side::Right,
            };
            check_spacing(spacing_mm)?;
            check_angle("--oblique-deg", oblique_deg)?;
            check_angle("--pose-deg", pose_deg)?;
            let generated = phantom::knee(&phantom::PhantomOptions {
                side,
                spacing_mm,
                oblique_deg,
                seed,
                pose_deg,
            });
            phantom::write_specimen(&out, "phantom", &generated)
                .map_err(kneeprep::error::output(&out))?;
            ui.note(&format!("phantom written to {}", out.display()));
        }
        Command::Demo {
            out,
            side,
            spacing_mm,
        } => {
            let side = match side {
                SideArg::Left => Side::Left,
                SideArg::Right => Side::Right,
            };
            check_spacing(spacing_mm)?;
            clear_stale(&out, Stage::Meshes, &[], &ui)?;
            let specimen = out.join("specimen");
            let generated = phantom::knee(&phantom::PhantomOptions {
                side,
                spacing_mm,
                ..Default::default()
            });
            phantom::write_specimen(&specimen, "demo", &generated)
                .map_err(kneeprep::error::output(&specimen))?;
            let path = specimen.join("pipeline.toml");
            let pipeline = Pipeline::load(&path)?;
            let timings = reporting_a_stop(&out, &Timings::default(), || {
                pipeline::every_stage(&pipeline, &path, &out, Some(false), &ui)
            })?;
            pipeline::report::write(&out, &timings, None)?;
            ui.note(&format!(
                "demo specimen in {}; results in {}",
                specimen.display(),
                out.display()
            ));
        }
    }
    Ok(())
}

/// Exit code of a run stopped by Ctrl-C or SIGTERM (128 + SIGINT, the shell's convention).
const INTERRUPTED: i32 = 130;

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Without the handler an interrupt would leave the temporary files being written behind.
    let handler = ctrlc::set_handler(|| {
        let removed = kneeprep::io::atomic::remove_in_flight();
        eprintln!(
            "kneeprep: interrupted; {removed} unfinished file(s) removed, finished ones kept"
        );
        std::process::exit(INTERRUPTED);
    });
    if let Err(e) = handler {
        eprintln!(
            "kneeprep: note: no interrupt handler ({e}); an interrupted run may leave .tmp-* files"
        );
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("kneeprep: error: {e}");
            ExitCode::from(e.exit_code() as u8)
        }
    }
}
