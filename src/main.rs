use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use kneeprep::config::{Pipeline, Side};
use kneeprep::progress::Ui;
use kneeprep::{phantom, pipeline};

/// Knee MRI segmentations → simulation-ready multibody knee models.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    /// Print nothing to stderr on success (no progress, no notes).
    #[arg(long, global = true)]
    quiet: bool,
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
    /// Print a NIfTI file's header, voxel → scanner transform and value range as JSON.
    NiftiInfo {
        /// A .nii, .nii.gz or .hdr file.
        file: PathBuf,
    },
    /// Generate the built-in demo specimen and run the pipeline on it.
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
enum SideArg {
    Left,
    Right,
}

fn run(cli: Cli) -> Result<(), kneeprep::Error> {
    let ui = Ui { quiet: cli.quiet };
    match cli.command {
        Command::SegmentToMesh {
            pipeline: path,
            out,
        } => {
            let pipeline = Pipeline::load(&path)?;
            let out_dir = pipeline::output_dir(&pipeline, out.as_deref());
            let stage = pipeline::segment_to_mesh::run(&pipeline, &out_dir, &ui)?;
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
            pipeline::coords::run(&pipeline, &path, &out_dir, &ui)?;
        }
        Command::NiftiInfo { file } => {
            let info = kneeprep::io::nifti::describe(&file)
                .map_err(kneeprep::io::segmentation::SegmentationError::from)?;
            println!(
                "{}",
                serde_json::to_string_pretty(&info).expect("info serialises")
            );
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
            let specimen = out.join("specimen");
            let labels = phantom::simple_knee(side, spacing_mm);
            phantom::write_specimen(&specimen, "demo", side, &labels)
                .map_err(kneeprep::error::output(&specimen))?;
            let pipeline = Pipeline::load(&specimen.join("pipeline.toml"))?;
            let stage = pipeline::segment_to_mesh::run(&pipeline, &out, &ui)?;
            ui.note(&format!(
                "demo specimen in {}; {} surfaces written to {}",
                specimen.display(),
                stage.surfaces.len(),
                out.join("meshes").display()
            ));
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("kneeprep: error: {e}");
            ExitCode::from(e.exit_code() as u8)
        }
    }
}
