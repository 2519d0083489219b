//! The simulation on the demo phantom: assessment, calibration and passive flexion to 130°,
//! its outputs, convergence, determinism and the physiological checks.

mod common;

use std::path::PathBuf;
use std::sync::OnceLock;

use kneeprep::config::Pipeline;
use kneeprep::pipeline::model::ModelStage;
use kneeprep::pipeline::simulate::SimulationRun;
use kneeprep::progress::Ui;
use kneeprep::simulate::{assessment, calibration, dynamics, flexion, statics, system::System};

struct Run {
    out: PathBuf,
    pipeline: Pipeline,
    stage: ModelStage,
    simulation: SimulationRun,
}

/// The demo phantom through `all --then-simulate`, once for every test here.
fn run() -> &'static Run {
    static RUN: OnceLock<Run> = OnceLock::new();
    RUN.get_or_init(|| simulated_phantom("simulation", kneeprep::config::Side::Right))
}

/// `all --then-simulate` of `pipeline` (read from `path`) into `out`, quietly.
fn all_then_simulate(
    pipeline: &Pipeline,
    path: &std::path::Path,
    out: &std::path::Path,
) -> (ModelStage, SimulationRun) {
    let stage = kneeprep::pipeline::model::run(pipeline, path, out, &common::QUIET).unwrap();
    let simulation = kneeprep::pipeline::simulate::run(
        pipeline,
        &stage.model,
        &stage.geometry,
        out,
        false,
        &common::QUIET,
    )
    .unwrap();
    (stage, simulation)
}

/// `all --then-simulate` of `variant`, which differs from the pipeline of `stage` in its
/// `[model]` and `[simulate]` keys alone, into `out`, quietly: its model built from `stage`'s
/// coords results ([`kneeprep::pipeline::model::from_coords`]) instead of meshing again.
fn model_variant_then_simulate(
    variant: &Pipeline,
    path: &std::path::Path,
    stage: &ModelStage,
    out: &std::path::Path,
) -> SimulationRun {
    let (model, geometry) =
        kneeprep::pipeline::model::from_coords(variant, path, &stage.coords, out, &common::QUIET)
            .unwrap();
    kneeprep::pipeline::simulate::run(variant, &model, &geometry, out, false, &common::QUIET)
        .unwrap()
}

/// The demo phantom of `side` through `all --then-simulate` in `<temp>/<name>/out`.
fn simulated_phantom(name: &str, side: kneeprep::config::Side) -> Run {
    let (dir, path, pipeline) = common::demo_phantom_of_side(name, side);
    let out = dir.join("out");
    let (stage, simulation) = all_then_simulate(&pipeline, &path, &out);
    Run {
        out,
        pipeline,
        stage,
        simulation,
    }
}

fn csv(path: &std::path::Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| {
            l.split(',')
                .map(|v| match v {
                    "true" => 1.0,
                    "false" => 0.0,
                    // A quoted text field (convergence.csv's last retried step), or an
                    // empty one (its increment at extension, which is settled).
                    v if v.starts_with('"') || v.is_empty() => f64::NAN,
                    v => v.parse().unwrap(),
                })
                .collect()
        })
        .collect();
    (header, rows)
}

#[test]
fn outputs_cover_0_to_130_degrees_every_degree() {
    let r = run();
    let (header, rows) = csv(&r.out.join("kinematics.csv"));
    assert_eq!(
        header,
        [
            "flexion_deg",
            "varus_deg",
            "internal_deg",
            "medial_mm",
            "anterior_mm",
            "proximal_mm",
            "femur_rotation_deg"
        ]
    );
    assert_eq!(rows.len(), 131);
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row[6], k as f64);
        assert!(row.iter().all(|v| v.is_finite()));
    }
    // Grood–Suntay flexion follows the femur's rotation (the tibia's own rotations are small);
    // at extension it is the angle between the frames' long axes (−6.6° on the phantom, whose
    // femoral shaft lies anterior of the epicondylar axis, as on a real femur).
    let (first, last) = (&rows[0], rows.last().unwrap());
    assert!(first[0].abs() < 10.0, "{first:?}");
    assert!(
        (last[0] - first[0] - last[6]).abs() < 5.0,
        "{first:?} {last:?}"
    );
    let (header, rows) = csv(&r.out.join("ligament_forces.csv"));
    for s in [
        "ACL_N", "PCL_N", "LCL_N", "sMCL_N", "POL_N", "ALL_N", "OPL_N",
    ] {
        assert!(header.iter().any(|h| h == s), "{s} in {header:?}");
    }
    assert_eq!(rows.len(), 131);
    let (header, rows) = csv(&r.out.join("fiber_forces.csv"));
    assert_eq!(header.len(), 46);
    assert!(rows.iter().flatten().all(|v| *v >= 0.0), "tension only");
    // A fibre pulls exactly while it is longer than its slack length (quasi-static: no
    // damping), the posterior capsule only up to 30°. Over the first 0.1 mm the law's STEP
    // switch makes the toe's force grow as the fourth power of the elongation, so within
    // 5 µm of l0 it can be below the file's 6 decimals (the demo: sMCL_Prox_A 1.8 µm past
    // its l0 at 6°, sMCL_Prox_C 1.9 µm at 51°, both 0 N).
    let (length_header, lengths) = csv(&r.out.join("fiber_lengths.csv"));
    assert_eq!(length_header.len(), 46);
    let slack: Vec<(String, f64)> = std::fs::read_to_string(r.out.join("slack_lengths.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].to_string(), f[3].parse().unwrap())
        })
        .collect();
    for (fibre, l0) in &slack {
        let k = header
            .iter()
            .position(|h| *h == format!("{fibre}_N"))
            .unwrap();
        assert_eq!(length_header[k], format!("{fibre}_mm"));
        let capsule = fibre.starts_with("PMC") || fibre.starts_with("PLC");
        for (force, length) in rows.iter().zip(&lengths) {
            if capsule && force[0] > 30.0 {
                continue;
            }
            let pulls = force[k] > 0.0;
            assert!(
                if pulls {
                    length[k] > *l0
                } else {
                    length[k] <= *l0 + 0.005
                },
                "{fibre} at {}°: {} N, {} mm against l0 {l0} mm",
                force[0],
                force[k],
                length[k]
            );
        }
    }
    let (header, _) = csv(&r.out.join("contact_forces.csv"));
    assert!(header.contains(&"medial_tf_N".to_string()));
    assert!(header.contains(&"lateral_tf_N".to_string()));
    for f in [
        "assessment.json",
        "calibration.json",
        "slack_lengths.csv",
        "poses.csv",
        "sanity.json",
    ] {
        assert!(r.out.join(f).is_file(), "{f}");
    }
}

#[test]
fn every_plot_is_drawn_and_not_blank() {
    let r = run();
    for (name, size) in [
        ("kinematics", (1560, 760)),
        ("ligament_forces", (900, 560)),
        ("contact_forces", (900, 560)),
        ("calibration", (900, 480)),
        ("convergence", (1560, 380)),
        ("fibre_strains", (1560, 760)),
    ] {
        let png = r.out.join(format!("plots/{name}.png"));
        let image = image::open(&png).unwrap().to_rgb8();
        assert_eq!(image.dimensions(), size, "{name}");
        // Not blank: a fair share of the pixels are neither white nor grey.
        let coloured = image
            .pixels()
            .filter(|p| {
                let [r, g, b] = p.0;
                r.max(g).max(b) - r.min(g).min(b) > 60
            })
            .count();
        assert!(coloured > 500, "{name}: {coloured} coloured pixels");
        let svg = std::fs::read_to_string(r.out.join(format!("plots/{name}.svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.len() > 2000, "{name}.svg");
    }
    // The QC pictures: one slice overlay per tissue, the tibial ellipses, the wedges.
    let qc: Vec<PathBuf> = std::fs::read_dir(r.out.join("qc"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(qc.len(), 10 + 2, "{qc:?}");
    for png in &qc {
        let image = image::open(png).unwrap().to_rgb8();
        let (w, h) = image.dimensions();
        assert!(w >= 250 && h >= 200, "{}: {w}×{h}", png.display());
        let coloured = image
            .pixels()
            .filter(|p| {
                let [r, g, b] = p.0;
                r.max(g).max(b) - r.min(g).min(b) > 60
            })
            .count();
        assert!(coloured > 100, "{}: {coloured}", png.display());
    }
}

/// `plots/knee_poses.png` shows the model at 0, 30, …, 120 and 130°, from the lateral side
/// with the femur fixed, from the front with the tibia fixed and the plateau from above: in
/// each row the fixed bone is drawn in the same place in every column, and the moving one is
/// not.
#[test]
fn the_knee_pose_sheet_holds_each_rows_bone_still() {
    use kneeprep::report::render::{panel_origin, sheet_size, PANEL_PX};
    let r = run();
    let image = image::open(r.out.join("plots/knee_poses.png"))
        .unwrap()
        .to_rgb8();
    assert_eq!(image.dimensions(), sheet_size(3, 6));
    // Bone is drawn beige (222, 210, 180) times its light: the fibres over it are orange,
    // red or grey, the cartilage blue, the menisci green.
    let bone = |p: &image::Rgb<u8>| {
        let [r, g, b] = p.0.map(f64::from);
        r > g && g > b && b >= 0.7 * r
    };
    // Of the bone pixels of a rectangle (x and y ranges within the panel) in column `a` of a
    // sheet row, the share that column `b` draws the same.
    let still =
        |row: usize, a: usize, b: usize, xs: std::ops::Range<u32>, ys: std::ops::Range<u32>| {
            let (pa, pb) = (panel_origin(row, a), panel_origin(row, b));
            let (mut bone_pixels, mut equal) = (0, 0);
            for y in ys.clone() {
                for x in xs.clone() {
                    let p = image.get_pixel(pa.0 + x, pa.1 + y);
                    if bone(p) {
                        bone_pixels += 1;
                        equal += usize::from(p == image.get_pixel(pb.0 + x, pb.1 + y));
                    }
                }
            }
            assert!(bone_pixels > 1000, "row {row}: {bone_pixels} bone pixels");
            equal as f64 / bone_pixels as f64
        };
    let (half, quarter) = (PANEL_PX / 2, PANEL_PX / 4);
    // Below the captions and clear of the tibia, which swings up behind the femur in deep
    // flexion: the femur's shaft and condyles in the top right of the lateral views.
    let femur = || (half..PANEL_PX, quarter / 2..quarter + quarter / 2);
    // The tibial shaft at the bottom of the front views.
    let tibia = || (0..PANEL_PX, 3 * quarter..PANEL_PX);
    for column in 1..6 {
        let femur_still = still(0, 0, column, femur().0, femur().1);
        let tibia_still = still(1, 0, column, tibia().0, tibia().1);
        // The other way round, the moving bone: the femur of the front views, the tibia of
        // the lateral ones.
        let femur_moves = still(1, 0, column, 0..PANEL_PX, femur().1);
        let tibia_moves = still(0, 0, column, tibia().0, tibia().1);
        // The plateau from above: the tibia's bone still, but for where the menisci, the
        // meniscal attachments and the centres of pressure move over it (measured 0.92–0.95).
        let plateau_still = still(2, 0, column, 0..PANEL_PX, 0..PANEL_PX);
        assert!(
            plateau_still > 0.8,
            "column {column}: plateau {plateau_still:.3}"
        );
        // Measured on the demo: 0.97–1.00 still (fibres crossing the femur), at most 0.001
        // moving.
        assert!(
            femur_still > 0.9 && tibia_still > 0.9,
            "column {column}: femur {femur_still:.3}, tibia {tibia_still:.3} drawn the same"
        );
        assert!(
            femur_moves < 0.2 && tibia_moves < 0.2,
            "column {column}: the moving femur {femur_moves:.3}, tibia {tibia_moves:.3}"
        );
    }
}

/// The left demo knee is the right one mirrored (sampled on its own voxel grid): read in the
/// Grood–Suntay table's anatomical signs, it flexes as the right one does. Every stage's
/// side convention is in this path — the frames, the model's flexion axis and cuts, the
/// kinematics — and a sign wrong in any would turn a coordinate's curve over.
#[test]
fn the_left_knee_flexes_as_the_right_one_mirrored() {
    let right = run();
    let left_run = simulated_phantom("simulation-left", kneeprep::config::Side::Left);
    let (out, left) = (&left_run.out, &left_run.simulation);
    assert_eq!(left.rows.len(), right.simulation.rows.len());
    let (mut angle, mut length) = (0.0_f64, 0.0_f64);
    for (l, r) in left.rows.iter().zip(&right.simulation.rows) {
        let (a, b) = (&l.coordinates, &r.coordinates);
        for (x, y) in [
            (a.flexion_rad, b.flexion_rad),
            (a.varus_rad, b.varus_rad),
            (a.internal_rad, b.internal_rad),
        ] {
            angle = angle.max((x - y).abs().to_degrees());
        }
        for (x, y) in [
            (a.medial_mm, b.medial_mm),
            (a.anterior_mm, b.anterior_mm),
            (a.proximal_mm, b.proximal_mm),
        ] {
            length = length.max((x - y).abs());
        }
    }
    // Measured: 0.434° and 0.778 mm, what the two voxel grids make of the same surfaces; a
    // sign turned over would put a curve tens of degrees or millimetres off.
    eprintln!("left vs right: {angle:.3}° {length:.3} mm");
    assert!(angle < 0.5 && length < 1.2, "{angle:.3}°, {length:.3} mm");
    // The line the femur turned about, mirrored: FemCS Z is posterior on the right knee and
    // anterior on the left, and the axis is taken along the flexion axis, +Y on the right, −Y
    // on the left, so its mirror image keeps z and turns x and y over.
    // An interval's axis is a difference of two poses, each of which the two voxel grids move
    // by up to `angle`: a turn of θ then moves its direction by up to about 2·angle/θ, most
    // over the last 10°. Measured: 1.70° of tilt and 0.043 of z over 120–130° (bounds of
    // 5.0° and 0.088), within 0.27° and 0.005 over the longer intervals (bounds of 1.7° and
    // 0.03); turning a component over would be off by 0.07–0.4.
    let pairs = left
        .sanity
        .flexion_axes
        .iter()
        .zip(&right.simulation.sanity.flexion_axes);
    assert_eq!(left.sanity.flexion_axes.len(), 6);
    for (l, r) in pairs {
        eprintln!(
            "axis {}–{}°: left {l:?}\n right {r:?}",
            l.from_deg, l.to_deg
        );
        let bound = (2.0 * angle / r.turn_deg).max(0.03);
        assert!((l.tilt_deg - r.tilt_deg).abs() < bound.to_degrees());
        assert!((l.turn_deg - r.turn_deg).abs() < 0.5);
        assert!(
            (l.x + r.x).abs() < bound && (l.y + r.y).abs() < bound && (l.z - r.z).abs() < bound
        );
    }
    let (header, left_forces) = csv(&out.join("ligament_forces.csv"));
    let (right_header, right_forces) = csv(&right.out.join("ligament_forces.csv"));
    assert_eq!(header, right_header);
    for structure in ["ACL_N", "PCL_N", "LCL_N", "sMCL_N", "POL_N"] {
        let k = header.iter().position(|h| h == structure).unwrap();
        let peak = right_forces.iter().map(|r| r[k]).fold(0.0, f64::max);
        let off = left_forces
            .iter()
            .zip(&right_forces)
            .map(|(l, r)| (l[k] - r[k]).abs())
            .fold(0.0, f64::max);
        // Measured: 1.2 % (POL) to 5.1 % (PCL) of the peak, and 8.9 N of the LCL's 27.6 N at
        // 128°, in its toe, where the grids' 0.78 mm moves a slack fibre's small force most.
        eprintln!("{structure}: {off:.2} N of a {peak:.1} N peak");
        assert!(
            off < (0.12 * peak).max(10.0),
            "{structure}: {off:.2} N of a {peak:.1} N peak"
        );
    }
}

/// The fibula is optional (SPEC §0): without its label, the LCL's, FFL's and lateral
/// coronary ligament's fibula ends are taken as given on the tibia's body, said in the model's
/// warnings, and the knee flexes as with it — the fibula is rigid with the tibia and nothing
/// touches it, and the quasi-static solve has no gravity for its mass to change (measured:
/// the same kinematics and ligament forces bit for bit).
#[test]
fn without_a_fibula_the_knee_is_built_and_flexes_as_with_it() {
    let r = run();
    let dir = common::temp_dir("simulation-no-fibula");
    let specimen = r.out.parent().unwrap().join("specimen");
    let text = std::fs::read_to_string(specimen.join("pipeline.toml")).unwrap();
    let path = specimen.join("pipeline_without_fibula.toml");
    let without: String = text
        .lines()
        .filter(|l| !l.starts_with("fibula = "))
        .map(|l| format!("{l}\n"))
        .collect();
    assert!(text.contains("\nfibula = ") && !without.contains("\nfibula = "));
    std::fs::write(&path, without).unwrap();
    let pipeline = Pipeline::load(&path).unwrap();
    let out = dir.join("out");
    let (stage, _) = all_then_simulate(&pipeline, &path, &out);
    assert!(!stage.geometry.parts.contains_key("fibula"));
    let mut unchecked = vec![];
    for (fibre, with) in stage.model.fibres.iter().zip(&r.stage.model.fibres) {
        assert_eq!(fibre.name, with.name);
        for (end, with) in fibre.ends.iter().zip(&with.ends) {
            assert_eq!((end.point_mm, &end.body), (with.point_mm, &with.body));
            if with.surface.as_deref() == Some("fibula") {
                assert_eq!(end.surface, None, "{}", fibre.name);
                unchecked.push(fibre.name.as_str());
            } else {
                assert_eq!(end.surface, with.surface, "{}", fibre.name);
            }
        }
    }
    assert_eq!(unchecked, ["LCL", "FFL", "LM_LatCoron"]);
    assert!(
        stage.model.warnings.contains(
            &"no fibula mesh: the fibula ends of LCL, FFL, LM_LatCoron are taken as given, on \
              the tibia's body, unchecked against a surface"
                .to_string()
        ),
        "{:?}",
        stage.model.warnings
    );
    for file in [
        "kinematics.csv",
        "ligament_forces.csv",
        "contact_forces.csv",
    ] {
        assert!(
            std::fs::read(out.join(file)).unwrap() == std::fs::read(r.out.join(file)).unwrap(),
            "{file} differs without the fibula"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `kneeprep simulate` in `edited` on run `r`'s meshes with `model` as its `model.json`.
fn simulate_edited(r: &Run, edited: &std::path::Path, model: &serde_json::Value) -> SimulationRun {
    write_edited(r, edited, model);
    simulate_saved(r, edited).unwrap()
}

/// The message of `kneeprep simulate` refusing what `edited` holds (`what`, for the panic if it
/// does not): an input error (exit 2), before any output is written.
fn refused(r: &Run, edited: &std::path::Path, what: &str) -> String {
    let Err(e) = simulate_saved(r, edited) else {
        panic!("simulated {what}");
    };
    assert_eq!(e.exit_code(), 2, "{e}");
    assert!(!edited.join("assessment.json").exists());
    e.to_string()
}

/// `kneeprep simulate` in `edited` with run `r`'s options, on what `edited` holds.
fn simulate_saved(r: &Run, edited: &std::path::Path) -> Result<SimulationRun, kneeprep::Error> {
    kneeprep::pipeline::simulate::run_saved(
        edited,
        &r.out.join("resolved.toml"),
        edited,
        false,
        &common::QUIET,
    )
}

/// A run directory in `edited` with `model` as its `model.json` and the run's `model/`.
fn write_edited(r: &Run, edited: &std::path::Path, model: &serde_json::Value) {
    std::fs::write(edited.join("model.json"), model.to_string()).unwrap();
    std::fs::create_dir_all(edited.join("model")).unwrap();
    for e in std::fs::read_dir(r.out.join("model")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), edited.join("model").join(e.file_name())).unwrap();
    }
}

/// `kneeprep simulate` on the run's `model.json` and `model/` gives `all --then-simulate`'s
/// numbers bit for bit (both simulate what the files hold), and it reads the model as it is
/// there: twice the ACL's stiffness in `model.json` and, calibrated to the same 37 N at
/// extension, the ACL carries more in flexion.
#[test]
fn the_saved_model_simulates_to_the_same_numbers_and_edits_take_effect() {
    let r = run();
    let again = common::temp_dir("simulation-saved");
    let saved = kneeprep::pipeline::simulate::run_saved(
        &r.out,
        &r.out.join("resolved.toml"),
        &again,
        false,
        &common::QUIET,
    )
    .unwrap();
    for file in [
        "kinematics.csv",
        "ligament_forces.csv",
        "fiber_forces.csv",
        "contact_forces.csv",
        "convergence.csv",
        "poses.csv",
    ] {
        assert_eq!(
            std::fs::read(r.out.join(file)).unwrap(),
            std::fs::read(again.join(file)).unwrap(),
            "{file}"
        );
    }
    assert!(again.join("resolved.toml").is_file());
    // What was simulated, by digest: the model, the pipeline file, every mesh of model/.
    let inputs: serde_json::Value =
        serde_json::from_slice(&std::fs::read(again.join("simulation_inputs.json")).unwrap())
            .unwrap();
    let inputs = inputs["inputs"].as_array().unwrap();
    let (bytes, sha256) =
        kneeprep::io::digest::sha256(std::fs::File::open(r.out.join("model.json")).unwrap())
            .unwrap();
    assert_eq!(inputs[0]["role"], "model");
    assert_eq!(inputs[0]["bytes"], bytes);
    assert_eq!(inputs[0]["sha256"], sha256.as_str());
    assert_eq!(inputs[1]["role"], "pipeline");
    let parts: usize = r.stage.model.bodies.iter().map(|b| b.parts.len()).sum();
    let meshes: Vec<&serde_json::Value> = inputs
        .iter()
        .filter(|i| i["role"].as_str().unwrap().starts_with("mesh:") && i["sha256"].is_string())
        .collect();
    assert_eq!(meshes.len(), parts);
    let femur = meshes.iter().find(|i| i["role"] == "mesh:femur").unwrap();
    let (_, femur_sha256) =
        kneeprep::io::digest::sha256(std::fs::File::open(r.out.join("model/femur.stl")).unwrap())
            .unwrap();
    assert_eq!(femur["sha256"], femur_sha256.as_str());
    // Everything the simulation wrote is an output `pipeline::stale` knows: a simulation
    // redone there removes it all, and leaves the pipeline as run.
    let timings = kneeprep::pipeline::report::Timings {
        simulation_s: saved.timings_s.clone(),
        ..Default::default()
    };
    kneeprep::pipeline::report::write(&again, &timings, None).unwrap();
    kneeprep::pipeline::stale::clear(&again, kneeprep::pipeline::stale::Stage::Simulation, &[])
        .unwrap();
    assert_eq!(common::files_under(&again), ["resolved.toml"]);

    let edited = common::temp_dir("simulation-edited");
    let mut model: serde_json::Value =
        serde_json::from_slice(&std::fs::read(r.out.join("model.json")).unwrap()).unwrap();
    for fibre in model["fibres"].as_array_mut().unwrap() {
        if fibre["structure"] == "ACL" {
            let k = fibre["stiffness_n_per_mm"].as_f64().unwrap();
            fibre["stiffness_n_per_mm"] = serde_json::json!(2.0 * k);
        }
    }
    let stiff = simulate_edited(r, &edited, &model);
    let acl = |sim: &SimulationRun, i: usize| {
        sim.system
            .model
            .fibres
            .iter()
            .enumerate()
            .filter(|(_, f)| f.structure == "ACL")
            .map(|(k, _)| sim.rows[i].evaluation.fibre_tension_n[k])
            .sum::<f64>()
    };
    let group = |sim: &SimulationRun| {
        sim.calibration
            .groups
            .iter()
            .find(|g| g.group == "ACL")
            .unwrap()
            .achieved_n
    };
    assert!((group(&stiff) - 37.0).abs() <= 0.05 && (group(&saved) - 37.0).abs() <= 0.05);
    eprintln!(
        "ACL fibre tensions at 90°: {:.1} N, with twice the stiffness {:.1} N",
        acl(&saved, 90),
        acl(&stiff, 90)
    );
    assert!(acl(&stiff, 90) > 1.2 * acl(&saved, 90));
}

/// An insertion edited in `model.json` off its bone, or off its meniscus wedge, is refused
/// before anything is simulated, naming the fibre end and the surface, as `kneeprep all`
/// refuses one in `insertions.csv`: a femoral end moved 50 mm, and a meniscal horn's end moved
/// 6 mm proximally (4.75 mm from its wedge on the demo; before, ends on a meniscus were not
/// checked here).
#[test]
fn an_insertion_edited_off_its_bone_is_refused() {
    let r = run();
    let model: serde_json::Value =
        serde_json::from_slice(&std::fs::read(r.out.join("model.json")).unwrap()).unwrap();
    for (surface, axis, by_mm) in [("femur", 0, 50.0), ("medial_meniscus", 2, 6.0)] {
        let (k, fibre) = model["fibres"]
            .as_array()
            .unwrap()
            .iter()
            .enumerate()
            .find(|(_, f)| f["ends"][0]["surface"] == surface)
            .unwrap();
        let name = fibre["name"].as_str().unwrap().to_string();
        let body = fibre["ends"][0]["body"].as_str().unwrap().to_string();
        let mut edited_model = model.clone();
        let coordinate = &mut edited_model["fibres"][k]["ends"][0]["point_mm"][axis];
        *coordinate = serde_json::json!(coordinate.as_f64().unwrap() + by_mm);
        let edited = common::temp_dir(&format!("simulation-insertion-off-{surface}"));
        write_edited(r, &edited, &edited_model);
        let message = refused(
            r,
            &edited,
            &format!("{name} with its {body} end {by_mm} mm off"),
        );
        assert!(
            message.contains(&format!("fibres[{k}] ({name}).ends[0].point_mm lies"))
                && message.contains(&format!("from the {body} surface"))
                && message.contains("max_insertion_distance_mm"),
            "{message}"
        );
    }
}

/// A model part saved as binary STL with a NaN coordinate (binary STL stores any f32) is refused
/// naming the file, the facet and what was expected. Before, the NaN vertex slipped through
/// every contact query and the run exited 0.
#[test]
fn a_part_with_a_coordinate_that_is_not_a_number_is_refused() {
    let r = run();
    let edited = common::temp_dir("simulation-nan-part");
    let model: serde_json::Value =
        serde_json::from_slice(&std::fs::read(r.out.join("model.json")).unwrap()).unwrap();
    write_edited(r, &edited, &model);
    let part = edited.join("model/lateral_tibial_cartilage.stl");
    let mut mesh = kneeprep::io::stl::read(&part).unwrap();
    let corner = mesh.triangles[5][1] as usize;
    mesh.vertices[corner].z = f64::NAN;
    kneeprep::io::stl::write(&part, &mesh, "edited", kneeprep::io::stl::StlFormat::Binary).unwrap();
    let message = refused(r, &edited, "a contact surface with a NaN vertex");
    assert!(
        message.contains("lateral_tibial_cartilage.stl")
            && message.contains("has the vertex (")
            && message.contains("NaN")
            && message.contains("expected finite coordinates (mm)"),
        "{message}"
    );
}

/// A slack length fixed in `model.json` (`"slack_rule": {"rule": "fixed"}`, its group taken
/// out of `calibration_groups`) is the one `kneeprep simulate` uses: here the ACL's fibres at
/// 110 % of their length at extension, slack there — the other groups still meet their
/// targets, and `slack_lengths.csv` gives back the lengths written.
#[test]
fn a_fixed_slack_length_is_kept_and_its_group_not_calibrated() {
    let r = run();
    let edited = common::temp_dir("simulation-fixed-slack");
    let mut model: serde_json::Value =
        serde_json::from_slice(&std::fs::read(r.out.join("model.json")).unwrap()).unwrap();
    let mut written = std::collections::BTreeMap::new();
    for fibre in model["fibres"].as_array_mut().unwrap() {
        if fibre["structure"] == "ACL" {
            let l0 = 1.1 * fibre["length_at_extension_mm"].as_f64().unwrap();
            fibre["slack_rule"] = serde_json::json!({"rule": "fixed"});
            fibre["slack_length_mm"] = serde_json::json!(l0);
            written.insert(fibre["name"].as_str().unwrap().to_string(), l0);
        }
    }
    model["calibration_groups"]
        .as_array_mut()
        .unwrap()
        .retain(|g| g["name"] != "ACL");
    let fixed = simulate_edited(r, &edited, &model);
    assert!(fixed.calibration.converged);
    assert!(fixed.calibration.groups.iter().all(|g| g.group != "ACL"));
    assert_eq!(
        fixed.calibration.groups.len() + 1,
        r.simulation.calibration.groups.len()
    );
    for g in &fixed.calibration.groups {
        assert!((g.achieved_n - g.target_n).abs() <= 0.05, "{g:?}");
    }
    let table = std::fs::read_to_string(edited.join("slack_lengths.csv")).unwrap();
    let rows: Vec<Vec<&str>> = table.lines().map(|l| l.split(',').collect()).collect();
    let l0_column = rows[0].iter().position(|h| *h == "l0_mm").unwrap();
    for (name, l0) in &written {
        let row = rows.iter().find(|row| row[0] == name).unwrap();
        let read: f64 = row[l0_column].parse().unwrap();
        assert!((read - l0).abs() < 1e-3, "{name}: {read} vs {l0}");
        let k = fixed
            .system
            .model
            .fibres
            .iter()
            .position(|f| &f.name == name)
            .unwrap();
        assert_eq!(fixed.system.model.fibres[k].slack_length_mm, *l0, "{name}");
        assert_eq!(
            fixed.rows[0].evaluation.fibre_tension_n[k], 0.0,
            "{name} slack at 0°"
        );
    }
}

/// `kneeprep simulate` with another pipeline file takes only its `[simulate]`: one that
/// resects a structure the model has is refused, naming the file and both lists, before
/// anything is simulated — else the intact knee would be simulated for a file that asks for
/// a resected one.
#[test]
fn another_pipeline_cannot_resect_a_written_model() {
    let r = run();
    let dir = common::temp_dir("simulation-other-resected");
    let resolved = std::fs::read_to_string(r.out.join("resolved.toml")).unwrap();
    assert!(resolved.contains("resected_structures = []\n"));
    let other = dir.join("acl.toml");
    std::fs::write(
        &other,
        resolved.replace(
            "resected_structures = []\n",
            "resected_structures = [\"ACL\"]\n",
        ),
    )
    .unwrap();
    let out = dir.join("out");
    let Err(e) =
        kneeprep::pipeline::simulate::run_saved(&r.out, &other, &out, false, &common::QUIET)
    else {
        panic!("simulated a model without the resection its pipeline file asks for");
    };
    let message = e.to_string();
    assert!(
        message.contains("acl.toml")
            && message.contains("resected_structures is [\"ACL\"]")
            && message.contains("leaves out []"),
        "{message}"
    );
    assert!(!out.join("kinematics.csv").exists());
}

/// A variant's model built from a run's coords results ([`kneeprep::pipeline::model::from_coords`])
/// is the one a whole run of the variant builds, file for file: the coords stage reads no
/// `[model]` key. The lenhart2015 test's variants are built so.
#[test]
fn a_model_variant_built_from_the_coords_results_is_a_whole_runs() {
    let r = run();
    let mut variant = r.pipeline.clone();
    variant.model.resected_structures = vec!["ACL".into()];
    let dir = common::temp_dir("simulation-model-variant");
    let (whole, from_coords) = (dir.join("whole"), dir.join("from_coords"));
    let path = r.out.join("resolved.toml");
    let stage = kneeprep::pipeline::model::run(&variant, &path, &whole, &common::QUIET).unwrap();
    assert_eq!(stage.model.resected_structures, ["ACL"]);
    kneeprep::pipeline::model::from_coords(
        &variant,
        &path,
        &r.stage.coords,
        &from_coords,
        &common::QUIET,
    )
    .unwrap();
    let mut files = vec![PathBuf::from("model.json")];
    for entry in std::fs::read_dir(whole.join("model")).unwrap() {
        files.push(std::path::Path::new("model").join(entry.unwrap().file_name()));
    }
    assert!(files.len() > 10, "{files:?}");
    for file in &files {
        assert!(
            std::fs::read(whole.join(file)).unwrap()
                == std::fs::read(from_coords.join(file)).unwrap(),
            "{} differs",
            file.display()
        );
    }
}

/// A copy of directory `from` at `to`, recursively.
fn copy_tree(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.path().is_dir() {
            copy_tree(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// Every file `all --then-simulate` writes is an output `pipeline::stale` knows, so that a
/// new run into the directory removes them all: a stage that starts writing a file of a new
/// name without saying so there fails this.
#[test]
fn a_new_run_removes_every_file_an_earlier_run_wrote() {
    let r = run();
    let dir = common::temp_dir("simulation-stale-all").join("run");
    copy_tree(&r.out, &dir);
    let timings = kneeprep::pipeline::report::Timings {
        simulation_s: r.simulation.timings_s.clone(),
        ..Default::default()
    };
    kneeprep::pipeline::report::write(&dir, &timings, None).unwrap();
    assert!(
        common::files_under(&dir).len() > 100,
        "{:?}",
        common::files_under(&dir)
    );
    kneeprep::pipeline::stale::clear(&dir, kneeprep::pipeline::stale::Stage::Meshes, &[]).unwrap();
    assert_eq!(common::files_under(&dir), Vec::<String>::new());
}

/// A simulation redone in a run directory first removes the earlier simulation's results:
/// when it fails, the directory holds the model and what this run finished, not the earlier
/// run's tables beside them as if they were this one's, and `report.html` says where it
/// stopped.
#[test]
fn a_failed_rerun_leaves_no_earlier_results_beside_its_own() {
    let r = run();
    let dir = common::temp_dir("simulation-stale").join("run");
    copy_tree(&r.out, &dir);
    let resolved = std::fs::read_to_string(dir.join("resolved.toml")).unwrap();
    assert!(resolved.contains("\nmax_iterations = 40\n"));
    // One Newton iteration cannot settle the knee: the contact assessment fails.
    std::fs::write(
        dir.join("resolved.toml"),
        resolved.replace("\nmax_iterations = 40\n", "\nmax_iterations = 1\n"),
    )
    .unwrap();
    // The report and timings the command line writes after a run (the shared run here is
    // the library's).
    let timings = kneeprep::pipeline::report::Timings {
        preparation_s: vec![("meshes, frames, cutting, model".into(), 2.5)],
        preparation_earlier: false,
        simulation_s: vec![("passive flexion".into(), 9.0)],
    };
    kneeprep::pipeline::report::write(&dir, &timings, None).unwrap();
    for earlier in [
        "report.html",
        "timings.json",
        "kinematics.csv",
        "sanity.json",
        "plots",
    ] {
        assert!(dir.join(earlier).exists(), "{earlier}");
    }
    let (code, _, stderr) = common::kneeprep(&["simulate", dir.to_str().unwrap(), "--quiet"]);
    assert_eq!(code, 1, "{stderr}");
    assert!(stderr.contains("did not converge"), "{stderr}");
    for gone in [
        "kinematics.csv",
        "ligament_forces.csv",
        "poses.csv",
        "sanity.json",
        "calibration.json",
        "plots",
    ] {
        assert!(!dir.join(gone).exists(), "{gone} left from the earlier run");
    }
    for kept in [
        "model.json",
        "model",
        "frames.json",
        "meshes",
        "resolved.toml",
    ] {
        assert!(dir.join(kept).exists(), "{kept}");
    }
    // The report is this run's: the stop first, the model, no earlier results.
    let report = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let stop =
        report.find("<h2 class=\"warn\">This run stopped</h2><pre>simulation: contact assessment");
    assert!(
        stop.is_some() && stop < report.find("<h2>Model</h2>"),
        "{report}"
    );
    for earlier in [
        "Physiological checks",
        "Slack-length calibration",
        "plots/kinematics.png",
        "passive flexion",
    ] {
        assert!(!report.contains(earlier), "{earlier} in the report");
    }
    // How long the model took to make is kept, as the earlier run's; the simulation's
    // timings went with its results.
    let kept = kneeprep::pipeline::report::Timings::of_the_model_in(&dir);
    assert_eq!(
        kept,
        kneeprep::pipeline::report::Timings {
            preparation_s: timings.preparation_s.clone(),
            preparation_earlier: true,
            simulation_s: vec![],
        }
    );
    let timings_json = std::fs::read_to_string(dir.join("timings.json")).unwrap();
    assert!(!timings_json.contains("passive flexion"), "{timings_json}");
    assert!(
        report.contains("the run that made the model (its timings.json)")
            && report.contains("meshes, frames, cutting, model</td><td>2.50</td>"),
        "{report}"
    );
}

/// Slack-length targets that cannot be met within the bounds (`max_percent = 0.5`) stop
/// `kneeprep simulate` with every group that fails and the file that holds them; with
/// `--allow-uncalibrated` the run goes on and every simulation output is marked — each file
/// named `_uncalibrated`, none left under its plain name, and `report.html` says so first. A
/// sweep that ends at 10° makes no PCL or posterior-capsule check, which compare angles past
/// 30°, and says so (before, both were "met" on the last row read as 30°).
#[test]
fn uncalibrated_targets_stop_the_run_unless_allowed_and_mark_every_output() {
    let r = run();
    let dir = common::temp_dir("simulation-uncalibrated").join("run");
    copy_tree(&r.out, &dir);
    let resolved = std::fs::read_to_string(dir.join("resolved.toml")).unwrap();
    let edited = resolved
        .replace("\nmax_percent = 10.0\n", "\nmax_percent = 0.5\n")
        .replace("\nflexion_max_deg = 130.0\n", "\nflexion_max_deg = 10.0\n");
    assert_eq!(edited.len(), resolved.len() - 2, "both keys edited");
    std::fs::write(dir.join("resolved.toml"), edited).unwrap();
    let simulated = || common::files_under(&dir);
    let (code, _, stderr) = common::kneeprep(&["simulate", dir.to_str().unwrap(), "--quiet"]);
    assert_eq!(code, 1, "{stderr}");
    for needle in [
        "missed its targets within ±0.5 %",
        "ACL 0.",
        "PCL_PM 0.",
        "see calibration_uncalibrated.json",
        "--allow-uncalibrated",
    ] {
        assert!(stderr.contains(needle), "{needle:?} in {stderr}");
    }
    let files = simulated();
    assert!(files.contains(&"calibration_uncalibrated.json".to_string()));
    assert!(
        !files
            .iter()
            .any(|f| f.starts_with("kinematics") || f.starts_with("plots/")),
        "{files:?}"
    );

    let (code, _, stderr) =
        common::kneeprep(&["simulate", dir.to_str().unwrap(), "--allow-uncalibrated"]);
    assert_eq!(code, 0, "{stderr}");
    let files = simulated();
    let simulation_outputs: Vec<&String> = files
        .iter()
        .filter(|f| {
            let stem = f.rsplit_once('.').map_or(f.as_str(), |(stem, _)| stem);
            let name = stem.trim_end_matches("_uncalibrated");
            f.starts_with("plots/")
                || [
                    "calibration",
                    "slack_lengths",
                    "kinematics",
                    "ligament_forces",
                    "fiber_forces",
                    "fiber_lengths",
                    "contact_forces",
                    "contact_points",
                    "meniscus_positions",
                    "convergence",
                    "poses",
                    "sanity",
                ]
                .contains(&name)
        })
        .collect();
    assert!(
        simulation_outputs.len() >= 12 + 16,
        "{simulation_outputs:?}"
    );
    for f in &simulation_outputs {
        assert!(f.contains("_uncalibrated."), "{f} is not marked");
    }
    assert!(
        stderr.contains("physiological checks: 6 of 7 met (sanity_uncalibrated.json)"),
        "{stderr}"
    );
    assert!(
        stderr.contains("not assessed: PCL force: the sweep ends at 10°, not past 30°"),
        "{stderr}"
    );
    let sanity: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("sanity_uncalibrated.json")).unwrap(),
    )
    .unwrap();
    let checks: Vec<&str> = sanity["checks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["check"].as_str().unwrap())
        .collect();
    assert!(!checks.contains(&"PCL force"), "{checks:?}");
    assert_eq!(sanity["not_assessed"].as_array().unwrap().len(), 2);
    assert!(sanity["pcl_at_30_n"].is_null() && sanity["capsule_above_31_n"].is_null());
    let report = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let banner = report.find("<h2 class=\"warn\">Uncalibrated</h2>");
    assert!(
        banner.is_some() && banner < report.find("<h2>Model</h2>"),
        "{report}"
    );
}

/// A `model.json` edited out of range is refused where it is read, naming the field, its
/// value and what was expected: never simulated into a silently wrong answer.
#[test]
fn an_edited_model_out_of_range_is_refused_naming_the_field() {
    let r = run();
    let dir = common::temp_dir("simulation-invalid");
    let written: serde_json::Value =
        serde_json::from_slice(&std::fs::read(r.out.join("model.json")).unwrap()).unwrap();
    type Edit = fn(&mut serde_json::Value);
    let cases: [(Edit, &str); 10] = [
        (
            |m| m["fibres"][0]["stiffness_n_per_mm"] = (-5.0).into(),
            "fibres[0] (sMCL_Prox_A).stiffness_n_per_mm is -5, expected a positive stiffness up to 1e6",
        ),
        (
            |m| m["contacts"][0]["params"]["stiffness"] = 1e300.into(),
            "contacts[0] (medial_tibiofemoral).params.stiffness is 1e300, expected a positive stiffness up to 1e6",
        ),
        (
            |m| m["wedge_joints"][0]["stiffness"]["kxy_n_per_mm"] = (-2e6).into(),
            "wedge_joints[0] (lateral_meniscus_joint_01_02).stiffness.kxy_n_per_mm is -2e6, expected a coupling within ±1e6",
        ),
        (
            |m| m["loads"]["compression_n"] = (-10.0).into(),
            "loads.compression_n is -10, expected 0 to 5000 N",
        ),
        (
            |m| m["contacts"][0]["params"]["stiffness"] = (-1.0).into(),
            "contacts[0] (medial_tibiofemoral).params.stiffness is -1",
        ),
        (
            |m| m["units"]["length"] = "m".into(),
            "units.length is \"m\", expected \"mm\"",
        ),
        (
            |m| m["joints"]["flexion_axis"] = serde_json::json!([0.0, 2.0, 0.0]),
            "joints.flexion_axis is [0.0, 2.0, 0.0] (length 2), expected a unit vector",
        ),
        (
            |m| m["fibres"][2]["ends"][1]["body"] = "fibula".into(),
            "fibres[2] (sMCL_Prox_P).ends[1].body is \"fibula\", expected one of the model's bodies",
        ),
        (
            |m| m["fibres"][12]["slack_rule"] = serde_json::json!({"rule": "fixed"}),
            "calibration_groups[0] (ACL).fibres names \"ACL_1\", whose slack_rule is {\"rule\":\"fixed\"}",
        ),
        (
            |m| {
                m["calibration_groups"][0]["fibres"]
                    .as_array_mut()
                    .unwrap()
                    .remove(0);
            },
            "fibres[12] (ACL_1).slack_rule.group is \"ACL\", whose fibres do not list \"ACL_1\"",
        ),
    ];
    for (edit, expected) in cases {
        let mut model = written.clone();
        edit(&mut model);
        let path = dir.join("model.json");
        std::fs::write(&path, model.to_string()).unwrap();
        let message = kneeprep::pipeline::model::read(&path)
            .unwrap_err()
            .to_string();
        assert!(
            message.contains(path.to_str().unwrap()) && message.contains(expected),
            "{message:?} should name the file and say {expected:?}"
        );
    }
    // The model as written passes.
    kneeprep::pipeline::model::read(&r.out.join("model.json")).unwrap();
}

/// `plots/knee_flexion.gif` animates the same three views every 5°: 27 frames from 0 to 130°,
/// each a column of the pose sheet, looping; from one frame to the next the femur moves in
/// the front view.
#[test]
fn the_flexion_animation_has_a_frame_every_5_degrees() {
    use image::AnimationDecoder;
    use kneeprep::report::render::{panel_origin, sheet_size, PANEL_PX};
    let r = run();
    let file =
        std::io::BufReader::new(std::fs::File::open(r.out.join("plots/knee_flexion.gif")).unwrap());
    let frames: Vec<image::RgbaImage> = image::codecs::gif::GifDecoder::new(file)
        .unwrap()
        .into_frames()
        .map(|f| f.unwrap().into_buffer())
        .collect();
    assert_eq!(frames.len(), 130 / 5 + 1);
    let (width, height) = sheet_size(3, 1);
    // The front view's top quarter: the femur, which moves against the fixed tibia.
    let band = |f: &image::RgbaImage| -> Vec<[u8; 4]> {
        let top = panel_origin(1, 0).1;
        (top..top + PANEL_PX / 4)
            .flat_map(|y| (0..PANEL_PX).map(move |x| (x, y)))
            .map(|(x, y)| f.get_pixel(x, y).0)
            .collect()
    };
    for pair in frames.windows(2) {
        assert_eq!(pair[1].dimensions(), (width, height));
        let changed = band(&pair[0])
            .iter()
            .zip(band(&pair[1]))
            .filter(|(a, b)| **a != *b)
            .count();
        assert!(
            changed > 200,
            "{changed} pixels of the femur's band changed"
        );
    }
}

#[test]
fn the_report_links_every_picture_and_needs_no_network() {
    let r = run();
    let timings = kneeprep::pipeline::report::Timings {
        simulation_s: vec![("test".into(), 1.0)],
        ..Default::default()
    };
    kneeprep::pipeline::report::write(&r.out, &timings, None).unwrap();
    let html = std::fs::read_to_string(r.out.join("report.html")).unwrap();
    let mut pictures = vec![];
    for sub in ["plots", "qc"] {
        for e in std::fs::read_dir(r.out.join(sub)).unwrap() {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            if name.ends_with(".png") {
                pictures.push(format!("{sub}/{name}"));
            }
        }
    }
    assert!(pictures.len() >= 14, "{pictures:?}");
    for p in &pictures {
        assert!(html.contains(&format!("<img src=\"{p}\"")), "{p}");
        // Each is captioned with what it shows, not its file name alone.
        assert!(
            html.contains(&format!("<figcaption><code>{p}</code>: ")),
            "{p} has no caption"
        );
    }
    for section in [
        "Meshes",
        "Frames",
        "Slack-length calibration",
        "resolved.toml",
        "Timings",
    ] {
        assert!(html.contains(section), "{section}");
    }
    assert!(!html.contains("<script") && !html.contains("http://") && !html.contains("https://"));
}

/// `poses.csv` holds every body's pose at every output angle. Read back by `kneeprep
/// kinematics` — each bone's body frame being FemCS at extension, so scanner ← body is
/// scanner ← FemCS — it gives the run's own `kinematics.csv` to the tables' precision (that
/// command writes 4 decimals).
#[test]
fn the_pose_table_gives_back_the_kinematics() {
    let r = run();
    let dir = common::temp_dir("poses");
    let frames = r.out.join("frames.json");
    let (_, femcs, _) = kneeprep::pipeline::kinematics::read_frames(&frames).unwrap();
    let m = femcs.scanner_from_frame().to_homogeneous();
    let rows: Vec<Vec<f64>> = (0..4)
        .map(|i| (0..4).map(|j| m[(i, j)]).collect())
        .collect();
    let bodies = serde_json::json!({ "femur": rows, "tibia": rows });
    std::fs::write(dir.join("bodies.json"), bodies.to_string()).unwrap();
    let (header, poses) = csv(&r.out.join("poses.csv"));
    assert_eq!(header[0], "time");
    let body_count = r.stage.model.bodies.len();
    assert_eq!(header.len(), 1 + 16 * body_count);
    assert_eq!(poses.len(), 131);
    // `kneeprep kinematics` of the run's poses with `bodies` into `out`, and `unit`'s flags.
    let kinematics = |bodies: &str, unit: &[&str], out: &str| {
        let poses = r.out.join("poses.csv");
        let (bodies, out) = (dir.join(bodies), dir.join(out));
        common::kinematics(&poses, &frames, &bodies, ["femur", "tibia"], unit, &out)
    };
    let (code, stderr) = kinematics("bodies.json", &["--pose-unit", "mm"], "kinematics.csv");
    assert_eq!(code, 0, "{stderr}");
    let (_, back) = csv(&dir.join("kinematics.csv"));
    let (_, run_rows) = csv(&r.out.join("kinematics.csv"));
    assert_eq!(back.len(), run_rows.len());
    for (a, b) in back.iter().zip(&run_rows) {
        for k in 0..6 {
            // `kneeprep kinematics` writes 4 decimals, the run 6.
            assert!((a[k] - b[k]).abs() <= 6e-5, "column {k}: {a:?} vs {b:?}");
        }
    }
    // The same millimetre table read as metres (the default unit), with the bodies' poses
    // given in metres too: the bones would lie metres apart, and the table is refused.
    let in_metres: Vec<Vec<f64>> = (0..4)
        .map(|i| {
            (0..4)
                .map(|j| m[(i, j)] * if j < 3 { 1000.0 } else { 1.0 })
                .collect()
        })
        .collect();
    let bodies = serde_json::json!({ "femur": in_metres, "tibia": in_metres });
    std::fs::write(dir.join("bodies_m.json"), bodies.to_string()).unwrap();
    let (code, stderr) = kinematics("bodies_m.json", &[], "metres.csv");
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("poses.csv: row 0:")
            && stderr.contains("expected within 200 mm of it: are the poses in m (--pose-unit)"),
        "{stderr}"
    );
    assert!(!dir.join("metres.csv").exists());
}

#[test]
fn compare_overlays_two_tables_with_their_rms_difference() {
    let r = run();
    let dir = common::temp_dir("compare");
    let text = std::fs::read_to_string(r.out.join("kinematics.csv")).unwrap();
    let rows: Vec<&str> = text.lines().collect();
    // The run's `rows` (header first) written as `name` with 1° more varus, then compared
    // with the run: (exit code, stdout, stderr).
    let compare_varus_plus_one = |name: &str, rows: &mut dyn Iterator<Item = &&str>| {
        let mut table = format!("{}\n", rows.next().unwrap());
        for line in rows {
            let mut f: Vec<String> = line.split(',').map(str::to_string).collect();
            f[1] = (f[1].parse::<f64>().unwrap() + 1.0).to_string();
            table += &(f.join(",") + "\n");
        }
        let csv = dir.join(format!("{name}.csv"));
        std::fs::write(&csv, table).unwrap();
        common::kneeprep(&[
            "compare",
            r.out.to_str().unwrap(),
            csv.to_str().unwrap(),
            "--out",
            dir.join(name).to_str().unwrap(),
        ])
    };
    let (code, stdout, stderr) = compare_varus_plus_one("shifted", &mut rows.iter());
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("varus: RMS 1.000 over 131 samples"),
        "{stdout}"
    );
    assert!(stdout.contains("internal: RMS 0.000"), "{stdout}");
    assert!(dir.join("shifted/compare.png").is_file() && dir.join("shifted/compare.csv").is_file());
    // Quiet prints nothing; the files hold the figures.
    let (code, stdout, stderr) = common::kneeprep(&[
        "--quiet",
        "compare",
        r.out.to_str().unwrap(),
        dir.join("shifted.csv").to_str().unwrap(),
        "--out",
        dir.join("shifted_quiet").to_str().unwrap(),
    ]);
    assert_eq!((code, stdout.as_str(), stderr.as_str()), (0, "", ""));
    assert!(dir.join("shifted_quiet/compare.csv").is_file());
    // A trial that flexes and extends, as a measured one does: the run's first 41 rows, then
    // back over 20 of them. Given as B, the run is interpolated at its angles.
    let (code, stdout, stderr) = compare_varus_plus_one(
        "trial",
        &mut rows[..=41].iter().chain(rows[21..=40].iter().rev()),
    );
    assert_eq!(code, 0, "{stderr}");
    let turn = rows[40].split(',').next().unwrap();
    assert!(
        stdout.contains(&format!("line 43: flexion {turn} turns back"))
            && stdout.contains("A interpolated at B's angles")
            && stdout.contains("varus: RMS 1.000 over 61 samples"),
        "{stdout}"
    );
    std::fs::write(dir.join("bad.csv"), "flexion_deg,varus_deg\n1,2\n3,4\n").unwrap();
    let (code, _, stderr) = common::kneeprep(&[
        "compare",
        r.out.to_str().unwrap(),
        dir.join("bad.csv").to_str().unwrap(),
        "--out",
        dir.join("out").to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("bad.csv") && stderr.contains("internal_deg"),
        "{stderr}"
    );

    // Two run directories: their ligament forces too. B is the run without its ACL column
    // (as a resected knee writes it) and with 1 N more on the LCL.
    let b = dir.join("b");
    std::fs::create_dir_all(&b).unwrap();
    std::fs::copy(r.out.join("kinematics.csv"), b.join("kinematics.csv")).unwrap();
    let forces = std::fs::read_to_string(r.out.join("ligament_forces.csv")).unwrap();
    let header: Vec<&str> = forces.lines().next().unwrap().split(',').collect();
    let (acl, lcl) = (
        header.iter().position(|h| *h == "ACL_N").unwrap(),
        header.iter().position(|h| *h == "LCL_N").unwrap(),
    );
    let edited: String = forces
        .lines()
        .enumerate()
        .map(|(i, line)| {
            let mut f: Vec<String> = line.split(',').map(str::to_string).collect();
            if i > 0 {
                f[lcl] = (f[lcl].parse::<f64>().unwrap() + 1.0).to_string();
            }
            f.remove(acl);
            f.join(",") + "\n"
        })
        .collect();
    std::fs::write(b.join("ligament_forces.csv"), edited).unwrap();
    // Its lateral meniscus 1 mm farther forward at every angle.
    let positions = std::fs::read_to_string(r.out.join("meniscus_positions.csv")).unwrap();
    let moved: String = positions
        .lines()
        .enumerate()
        .map(|(i, line)| {
            let mut f: Vec<String> = line.split(',').map(str::to_string).collect();
            if i > 0 {
                f[3] = (f[3].parse::<f64>().unwrap() + 1.0).to_string();
            }
            f.join(",") + "\n"
        })
        .collect();
    std::fs::write(b.join("meniscus_positions.csv"), moved).unwrap();
    let out = dir.join("runs");
    let (code, stdout, stderr) = common::kneeprep(&[
        "compare",
        r.out.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("the largest RMS difference ACL")
            && stdout.contains(
                "menisci: 4 positions compared (compare_menisci.csv); the largest RMS \
                 difference lateral_anterior 1.00 mm"
            ),
        "{stdout}"
    );
    let menisci = std::fs::read_to_string(out.join("compare_menisci.csv")).unwrap();
    assert!(
        menisci.contains("\nlateral_anterior,1.000000,131\n")
            && menisci.contains("\nmedial_anterior,0.000000,131\n"),
        "{menisci}"
    );
    assert!(out.join("compare_menisci.png").is_file());
    assert!(out.join("compare_ligaments.png").is_file());
    let table = std::fs::read_to_string(out.join("compare_ligaments.csv")).unwrap();
    let row = |structure: &str| -> Vec<String> {
        table
            .lines()
            .find(|l| l.starts_with(&format!("{structure},")))
            .unwrap()
            .split(',')
            .map(str::to_string)
            .collect()
    };
    assert_eq!(row("ACL")[1], "A");
    assert_eq!(row("ACL")[6], "", "no peak in B");
    assert_eq!(row("LCL")[1], "both");
    assert!((row("LCL")[2].parse::<f64>().unwrap() - 1.0).abs() < 1e-6);
    assert_eq!(row("PCL")[2].parse::<f64>().unwrap(), 0.0);
    assert!(!stdout.contains("not compared"), "{stdout}");

    // A run of an earlier version, without meniscus_positions.csv: said, not passed over.
    std::fs::remove_file(b.join("meniscus_positions.csv")).unwrap();
    let (code, stdout, stderr) = common::kneeprep(&[
        "compare",
        r.out.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        dir.join("older").to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains(&format!(
            "not compared: {} has no meniscus_positions.csv",
            b.display()
        )) && !stdout.contains("menisci:")
            && stdout.contains("ligament forces:"),
        "{stdout}"
    );
    assert!(!dir.join("older/compare_menisci.csv").exists());

    std::fs::write(b.join("ligament_forces.csv"), "flexion_deg,ACL\n0,1\n1,2\n").unwrap();
    let (code, _, stderr) = common::kneeprep(&[
        "compare",
        r.out.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("ligament_forces.csv") && stderr.contains("column ACL"),
        "{stderr}"
    );
}

#[test]
fn calibration_meets_every_target_within_005_n() {
    let r = run();
    let c = &r.simulation.calibration;
    assert!(c.converged);
    assert_eq!(c.groups.len(), 10);
    for g in &c.groups {
        eprintln!(
            "{}: {:.3} N of {} N at x = {:.2} %",
            g.group, g.achieved_n, g.target_n, g.percent
        );
        assert!((g.achieved_n - g.target_n).abs() <= 0.05, "{}", g.group);
        assert!(g.percent.abs() <= 10.0);
    }
    // slack_lengths.csv: the calibrated groups within ±10 %, the fixed rules exact.
    let text = std::fs::read_to_string(r.out.join("slack_lengths.csv")).unwrap();
    assert!(text.starts_with("fiber,structure,l_e_mm,l0_mm,percent_of_le\n"));
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let percent: f64 = f[4].parse().unwrap();
        let expected = match f[0] {
            "ALL" => Some(115.0),
            "PCL_5" | "PCL_6" | "PCL_7" => Some(110.0),
            _ => None,
        };
        match expected {
            Some(p) => assert!((percent - p).abs() < 1e-3, "{line}"),
            None if f[1].starts_with("MM_") || f[1].starts_with("LM_") => {}
            None => assert!((90.0..=110.0).contains(&percent), "{line}"),
        }
    }
}

#[test]
fn every_row_converged_and_the_assessment_left_no_pair_over_10_n() {
    let r = run();
    let options = &r.pipeline.simulate.statics;
    let floor = options.noise_floor_factor;
    for row in &r.simulation.rows {
        assert!(
            row.force_residual_n <= floor * options.force_tolerance_n
                && row.moment_residual_n_mm <= floor * options.moment_tolerance_n_mm,
            "{}°: {} N, {} N·mm",
            row.flexion_deg,
            row.force_residual_n,
            row.moment_residual_n_mm
        );
    }
    let limited = r.simulation.rows.iter().filter(|r| r.noise_limited).count();
    eprintln!("{limited} of 131 rows noise-limited");
    // Every Newton iteration evaluates at least one trial point, and every solve its start:
    // a row reached by n increments and i iterations took at least i + n evaluations (one
    // increment at 0°, two of 0.5° to each later angle). The table carries the same counts.
    let (header, table) = csv(&r.out.join("convergence.csv"));
    assert_eq!(header[3..5], ["iterations", "evaluations"]);
    let mut total = 0;
    for (row, line) in r.simulation.rows.iter().zip(&table) {
        let increments = if row.flexion_deg == 0.0 { 1 } else { 2 };
        assert!(
            row.evaluations >= row.iterations + increments,
            "{}°: {} evaluations, {} iterations",
            row.flexion_deg,
            row.evaluations,
            row.iterations
        );
        assert_eq!(
            (line[3], line[4]),
            (row.iterations as f64, row.evaluations as f64)
        );
        match row.increment_deg {
            Some(d) => assert_eq!(line[5], d),
            None => assert!(line[5].is_nan(), "{}°: {}", row.flexion_deg, line[5]),
        }
        retried_steps_are_where_the_increment_was_halved(row, 0.5);
        assert_eq!(line[8], row.retried.len() as f64);
        total += row.evaluations;
    }
    eprintln!("{total} evaluations of the system over the sweep");
    for p in &r.simulation.assessment.pairs {
        assert!(!p.over_limit, "{} {:.2} N", p.pair, p.force_after_n);
    }
    assert!(
        !r.simulation.assessment.noise_limited,
        "the extension settle converged within the tolerances"
    );
}

/// A row reached with a smaller increment than `increment_deg` went through failed steps, each
/// recorded between the previous output angle and this one.
fn retried_steps_are_where_the_increment_was_halved(row: &flexion::FlexionRow, increment_deg: f64) {
    // Extension is settled, not stepped to, and nothing there is retried.
    let Some(smallest) = row.increment_deg else {
        assert!(row.flexion_deg == 0.0 && row.retried.is_empty());
        return;
    };
    assert!(row.flexion_deg > 0.0, "extension has no increment");
    let halvings = (increment_deg / smallest).log2().round() as usize;
    assert!(
        row.retried.len() >= halvings,
        "{}°: increment {smallest}° after {} retried steps",
        row.flexion_deg,
        row.retried.len()
    );
    for e in &row.retried {
        assert!(
            e.angle_deg > row.flexion_deg - 1.0 && e.angle_deg <= row.flexion_deg + 1e-9,
            "{}°: a step retried at {}°",
            row.flexion_deg,
            e.angle_deg
        );
        assert!(!e.dominant.is_empty() && !e.worst.is_empty());
    }
}

#[test]
fn physiological_checks() {
    let r = run();
    let s = &r.simulation.sanity;
    eprintln!("{}", serde_json::to_string_pretty(s).unwrap());
    assert!(
        s.max_cartilage_penetration_mm <= 1.5,
        "{} mm at {}°",
        s.max_cartilage_penetration_mm,
        s.max_cartilage_penetration_at_deg
    );
    assert_eq!(
        s.capsule_above_31_n,
        Some(0.0),
        "MPC and LPC carry nothing above 30°"
    );
    // The demo phantom's findings, judged (the README says why three are not met): they
    // open sanity.json.
    let judged: Vec<(&str, bool)> = s.checks.iter().map(|c| (c.check.as_str(), c.met)).collect();
    assert_eq!(
        judged,
        [
            ("cartilage penetration", true),
            ("contact depth within each body", false),
            ("bone on bone", false),
            ("fibres through bone", false),
            ("tibial internal rotation with flexion", false),
            ("ACL force", false),
            ("PCL force", true),
            ("posterior capsule (MPC, LPC) above 30°", true),
            ("slack-length calibration", true),
        ]
    );
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(r.out.join("sanity.json")).unwrap()).unwrap();
    assert_eq!(
        written
            .as_object()
            .unwrap()
            .keys()
            .next()
            .map(String::as_str),
        Some("checks")
    );
    assert_eq!(
        written["checks"][4]["check"],
        "tibial internal rotation with flexion"
    );
    assert_eq!(written["checks"][4]["met"], false);
    // The bone guard's force as contact_forces.csv writes it (to 6 decimals): from where it
    // first bears, its largest value and angle.
    let (header, contact) = csv(&r.out.join("contact_forces.csv"));
    let guard = header.iter().position(|h| h == "bone_guard_N").unwrap();
    let bearing: Vec<&Vec<f64>> = contact.iter().filter(|row| row[guard] > 0.0).collect();
    let largest = bearing
        .iter()
        .max_by(|a, b| a[guard].total_cmp(&b[guard]))
        .unwrap();
    let bone = s.bone_on_bone.as_ref().unwrap();
    eprintln!("demo bone on bone: {bone:?}");
    assert_eq!(bone.from_deg, bearing[0][0]);
    assert_eq!(bone.at_deg, largest[0]);
    assert!((bone.force_n - largest[guard]).abs() < 1e-6);
    // At the back of the tibia, behind the plateau's centre (demo, 1 mm: 20.9 mm posterior).
    assert!(bone.on_the_tibia_mm[0] < -10.0, "{bone:?}");
    // Each structure's peak strain, as recomputed from the written fibre lengths over the
    // written slack lengths (printed to 6 and 3 decimals: within 0.01 %); the posterior
    // capsule's while it is on, below 31°.
    let (header, lengths) = csv(&r.out.join("fiber_lengths.csv"));
    let slack: Vec<(String, String, f64)> =
        std::fs::read_to_string(r.out.join("slack_lengths.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                (f[0].to_string(), f[1].to_string(), f[3].parse().unwrap())
            })
            .collect();
    let structures: std::collections::BTreeSet<&str> =
        slack.iter().map(|(_, s, _)| s.as_str()).collect();
    assert_eq!(s.peak_strains.len(), structures.len());
    assert!(s
        .peak_strains
        .windows(2)
        .all(|w| w[0].strain_percent >= w[1].strain_percent));
    for structure in structures {
        let mut largest = f64::NEG_INFINITY;
        let capsule = ["PMC", "PLC"].contains(&structure);
        for (fibre, _, l0) in slack.iter().filter(|(_, st, _)| st == structure) {
            let column = header
                .iter()
                .position(|h| *h == format!("{fibre}_mm"))
                .unwrap();
            for row in lengths.iter().filter(|row| !capsule || row[0] < 31.0) {
                largest = largest.max(100.0 * (row[column] / l0 - 1.0));
            }
        }
        let peak = s
            .peak_strains
            .iter()
            .find(|p| p.structure == structure)
            .unwrap();
        assert!(
            (peak.strain_percent - largest).abs() < 0.01,
            "{structure}: {} vs {largest}",
            peak.strain_percent
        );
    }
    // No fibre passes through bone at extension (the model's check); along the sweep, see
    // the_sweep_finds_the_straight_pcl_through_the_femur_in_deep_flexion.
    assert!(
        r.stage.model.warnings.is_empty(),
        "{:?}",
        r.stage.model.warnings
    );
}

/// The line the femur turned about on the tibia (`sanity.json`'s `flexion_axes`): 0–90°
/// first, then every 30° to 130°, each turning by about its interval, and near extension —
/// where the femur's and the tibia's frames still agree — tilted from FemCS Y towards the
/// long axis by what the Grood–Suntay internal rotation reads there: on a right knee a turn φ
/// about an axis with FemCS X component n_x turns the tibia internally by about φ n_x.
/// Measured: over 0–30° φ n_x is 4.84° and the internal rotation rises 5.05°; 0–90° turns
/// 90.3° about an axis 4.0° from Y.
#[test]
fn the_knee_flexes_about_a_line_near_the_flexion_axis() {
    let r = run();
    let axes = &r.simulation.sanity.flexion_axes;
    let spans: Vec<(f64, f64)> = axes.iter().map(|a| (a.from_deg, a.to_deg)).collect();
    assert_eq!(
        spans,
        [
            (0.0, 90.0),
            (0.0, 30.0),
            (30.0, 60.0),
            (60.0, 90.0),
            (90.0, 120.0),
            (120.0, 130.0)
        ]
    );
    for a in axes {
        eprintln!("{a:?}");
        assert!((a.turn_deg - (a.to_deg - a.from_deg)).abs() < 2.0, "{a:?}");
        assert!(a.tilt_deg < 20.0, "{a:?}");
        assert!(((a.x * a.x + a.y * a.y + a.z * a.z).sqrt() - 1.0).abs() < 1e-12);
        assert!(
            (a.y.acos().to_degrees() - a.tilt_deg).abs() < 1e-9,
            "right knee: along +Y"
        );
    }
    let rows = &r.simulation.rows;
    let internal = |deg: f64| {
        let row = rows.iter().find(|row| row.flexion_deg == deg).unwrap();
        row.coordinates.internal_rad.to_degrees()
    };
    let early = &axes[1];
    let from_axis = early.turn_deg * early.x;
    let read = internal(30.0) - internal(0.0);
    eprintln!("0–30°: {from_axis:.2}° from the axis, {read:.2}° read");
    assert!(
        (from_axis - read).abs() < 0.5,
        "{from_axis:.2}° vs {read:.2}°"
    );
    let json = std::fs::read_to_string(r.out.join("sanity.json")).unwrap();
    assert!(json.contains("\"flexion_axes\""));
}

/// The fibres' straight lines against the bones at every output angle (`sanity.json`): on the
/// demo phantom none lies deeper in a bone than the model's 0.5 mm tolerance before 20°, and in
/// deep flexion the PCL's lines cross the femur — the protocol's fibres are straight, with no
/// wrapping surface in the notch. Measured: PCL_4 3.85 mm deep at 120°, beyond 0.5 mm from
/// 45°; the lateral anterior horn through the tibia from 21° (2.5 mm at 122°). The posterior
/// capsule counts only while it is on.
#[test]
fn the_sweep_finds_the_straight_pcl_through_the_femur_in_deep_flexion() {
    let r = run();
    let s = &r.simulation.sanity;
    assert_eq!(s.fibre_in_bone_tolerance_mm, 0.5);
    for pair in s.fibres_in_bone.windows(2) {
        assert!(pair[0].depth_mm >= pair[1].depth_mm, "deepest first");
    }
    for f in &s.fibres_in_bone {
        eprintln!(
            "{} in the {}: {:.2} mm at {}°, beyond tolerance from {:?}°",
            f.fibre, f.bone, f.depth_mm, f.at_deg, f.beyond_tolerance_from_deg
        );
        assert!(f.beyond_tolerance_from_deg.is_none_or(|deg| deg >= 20.0));
        // Switched off above 31°, a capsule fibre's line is no fibre there: before it was
        // left out, the demo listed PLC_C, PLC_L, PMC_C and PMC_L, deepest at 130°.
        if f.fibre.starts_with("PMC") || f.fibre.starts_with("PLC") {
            assert!(f.at_deg <= 31.0, "{f:?}");
        }
    }
    let pcl = s
        .fibres_in_bone
        .iter()
        .find(|f| f.fibre == "PCL_4")
        .expect("PCL_4 enters a bone");
    assert_eq!(pcl.bone, "femur");
    assert!(pcl.depth_mm > 2.0 && pcl.at_deg > 90.0, "{pcl:?}");
    let json = std::fs::read_to_string(r.out.join("sanity.json")).unwrap();
    assert!(json.contains("\"fibres_in_bone\""));
    assert!(r.out.join("plots/fibres_in_bone.png").is_file());
}

/// A table of a medial and a lateral point on the tibia every 1° (`contact_points.csv`,
/// `meniscus_positions.csv`): its header checked, its 131 rows (`None` for an empty field).
fn plateau_table(path: &std::path::Path) -> Vec<Vec<Option<f64>>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "flexion_deg,medial_anterior_mm,medial_lateral_mm,lateral_anterior_mm,lateral_lateral_mm"
    );
    let rows: Vec<Vec<Option<f64>>> = lines
        .map(|l| l.split(',').map(|v| v.parse().ok()).collect())
        .collect();
    assert_eq!(rows.len(), 131);
    rows
}

/// Where the femur bears on the tibia (`contact_points.csv`, TibCS): at every angle each
/// plateau's centre of pressure lies on that plateau's cartilage disc — 13 mm in radius, its
/// centre 20 mm medial or lateral of the TibCS origin on the phantom — within 1 mm, as the
/// frames are found from the images; both plateaus bear it up to 120° at least; and
/// `sanity.json`'s rollback figures are the table's, of the opposite sign to the tibia's
/// Grood–Suntay anterior translation over 0–90° (the femur rolls back as the tibia moves
/// forward under it). Measured: at most 12.2 mm (medial) and 12.2 mm (lateral) from the disc
/// centres; by 90° the medial point has moved 12.5 mm posteriorly, the lateral one 11.1 mm;
/// both plateaus bear the femur to 130°, where the bone guard carries 571 N as well.
#[test]
fn each_plateau_bears_the_femur_on_its_cartilage() {
    let r = run();
    let rows = plateau_table(&r.out.join("contact_points.csv"));
    for row in &rows {
        for (side, disc_centre) in [(1, -20.0), (3, 20.0)] {
            let (Some(anterior), Some(lateral)) = (row[side], row[side + 1]) else {
                assert!(
                    row[0] > Some(120.0),
                    "a plateau carries no force at {row:?}"
                );
                continue;
            };
            let off = (anterior * anterior + (lateral - disc_centre).powi(2)).sqrt();
            assert!(off <= 14.0, "{off} mm off the disc centre at {:?}", row);
        }
    }
    let s = &r.simulation.sanity;
    for (change, side) in [
        (s.medial_contact_anterior_change_0_90_mm, 1),
        (s.lateral_contact_anterior_change_0_90_mm, 3),
    ] {
        let expected = rows[90][side].unwrap() - rows[0][side].unwrap();
        assert!(
            (change.unwrap() - expected).abs() < 1e-5,
            "{change:?} vs {expected}"
        );
        let tibia_forward = r.simulation.rows[90].coordinates.anterior_mm
            - r.simulation.rows[0].coordinates.anterior_mm;
        assert!(
            tibia_forward > 5.0 && expected < -5.0,
            "tibia {tibia_forward} mm forward, contact {expected} mm"
        );
    }
}

/// Where each meniscus sits (`meniscus_positions.csv`, TibCS, its wedges' centre of mass): at
/// extension on its own plateau — the phantom's menisci ring the cartilage discs, 20 mm
/// medial and lateral of the TibCS origin — within 7 mm of the disc centre; at every angle
/// on its side of the tibia; and `sanity.json`'s figures are the table's. Measured on this
/// 0.7 mm phantom: 0.15 and −0.32 mm anterior and 25.7 and 22.8 mm from the midline at
/// extension; by 90° the lateral meniscus has moved 9.5 mm posteriorly with the femur
/// rolling back, the medial one 0.9 mm, while the medial centre of pressure moved 12.5 mm.
#[test]
fn each_meniscus_is_followed_on_its_plateau() {
    let r = run();
    let rows: Vec<Vec<f64>> = plateau_table(&r.out.join("meniscus_positions.csv"))
        .into_iter()
        .map(|row| row.into_iter().map(Option::unwrap).collect())
        .collect();
    for (side, disc_centre) in [(1, -20.0), (3, 20.0)] {
        let (anterior, lateral) = (rows[0][side], rows[0][side + 1]);
        let off = (anterior * anterior + (lateral - disc_centre).powi(2)).sqrt();
        assert!(off < 7.0, "{off} mm off the disc centre at extension");
        assert!(rows.iter().all(|row| row[side + 1] * disc_centre > 0.0));
    }
    let s = &r.simulation.sanity;
    for (change, side) in [
        (s.medial_meniscus_anterior_change_0_90_mm, 1),
        (s.lateral_meniscus_anterior_change_0_90_mm, 3),
    ] {
        let expected = rows[90][side] - rows[0][side];
        assert!(
            (change.unwrap() - expected).abs() < 1e-5,
            "{change:?} vs {expected}"
        );
    }
    assert!(s.lateral_meniscus_anterior_change_0_90_mm.unwrap() < -3.0);
}

/// Golden outputs, in `fixtures/golden/<name>/`: what a change to any stage does to the
/// answers shows here first. Regenerate them with
/// `KNEEPREP_BLESS=1 cargo test --release --test simulation golden` (the demo phantom) or
/// `… lenhart2015` and say in the commit why the numbers moved.
const GOLDEN_FILES: [&str; 4] = [
    "kinematics.csv",
    "ligament_forces.csv",
    "contact_forces.csv",
    "slack_lengths.csv",
];

/// How far a golden column may be off: `absolute + relative × |golden|`.
#[derive(Clone, Copy)]
struct Tolerance {
    absolute: f64,
    relative: f64,
}

/// Per column of a golden CSV, from its header name. Kinematics to a fifth of the convergence
/// check's bound (halving the increment moves the path < 0.1° and 0.05 mm) so that a real
/// change of the path fails it; forces to 1 % or 0.05 N, a tenth of the calibration's target
/// tolerance near zero; slack lengths to their printed precision; the prescribed angles exactly.
fn golden_tolerance(file: &str, column: &str) -> Tolerance {
    let (absolute, relative) = match (file, column) {
        ("kinematics.csv", "femur_rotation_deg") => (1e-6, 0.0),
        ("kinematics.csv", c) if c.ends_with("_deg") => (0.02, 0.0),
        (_, "flexion_deg") => (1e-6, 0.0),
        ("kinematics.csv", _) => (0.01, 0.0),
        ("slack_lengths.csv", "percent_of_le") => (2e-4, 0.0),
        ("slack_lengths.csv", _) => (2e-6, 0.0),
        (_, _) => (0.05, 0.01),
    };
    Tolerance { absolute, relative }
}

/// The worst column of `file` against its golden copy: (column, row, value, golden), after
/// checking header, row count and text fields exactly.
fn golden_difference(file: &str, got: &str, golden: &str) -> Option<(String, usize, f64, f64)> {
    let rows = |text: &str| -> Vec<Vec<String>> {
        text.lines()
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect()
    };
    let (got, golden) = (rows(got), rows(golden));
    assert_eq!(got[0], golden[0], "{file}: the header changed");
    assert_eq!(got.len(), golden.len(), "{file}: the row count changed");
    let mut worst: Option<(f64, (String, usize, f64, f64))> = None;
    for (r, (row, expected)) in got.iter().zip(&golden).enumerate().skip(1) {
        assert_eq!(row.len(), expected.len(), "{file} row {r}");
        for ((column, v), e) in golden[0].iter().zip(row).zip(expected) {
            let (Ok(v), Ok(e)) = (v.parse::<f64>(), e.parse::<f64>()) else {
                assert_eq!(v, e, "{file} row {r}, {column}");
                continue;
            };
            let t = golden_tolerance(file, column);
            let excess = (v - e).abs() / (t.absolute + t.relative * e.abs());
            if excess > 1.0 && worst.as_ref().is_none_or(|(x, _)| excess > *x) {
                worst = Some((excess, (column.clone(), r, v, e)));
            }
        }
    }
    worst.map(|(_, w)| w)
}

/// What the stages before the simulation made of a run, in `stages.json` beside the golden
/// CSVs, so that a change shows at the stage it was made in: each mesh's size, volume and
/// area (`mesh_report.json`), the two frames (`frames.json`), the cartilage split and the
/// meniscus wedges (`cuts.json`), and the model's bodies, fibres and contact pairs.
fn stage_summary(out: &std::path::Path) -> serde_json::Value {
    let read = |file: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(out.join(file)).unwrap()).unwrap()
    };
    let (meshes, frames, cuts, model) = (
        read("mesh_report.json"),
        read("frames.json"),
        read("cuts.json"),
        read("model.json"),
    );
    let pick = |from: &serde_json::Value, keys: &[&str]| -> serde_json::Value {
        keys.iter()
            .map(|k| (k.to_string(), from[*k].clone()))
            .collect()
    };
    let tissues: serde_json::Map<String, serde_json::Value> = meshes["tissues"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(tissue, t)| {
            let kept = pick(t, &["triangles", "vertices", "volume_mm3", "area_mm2"]);
            (tissue.clone(), kept)
        })
        .collect();
    let menisci: serde_json::Map<String, serde_json::Value> = cuts["menisci"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(m, c)| (m.clone(), pick(c, &["count", "span_deg", "radius_mm"])))
        .collect();
    let count = |key: &str| model[key].as_array().unwrap().len();
    serde_json::json!({
        "meshes": tissues,
        "frames": pick(&frames, &["femur_from_scanner", "tibia_from_scanner"]),
        "cartilage_split": pick(
            &cuts["splits"]["femoral_cartilage"],
            &["point_mm", "medial_volume_mm3", "lateral_volume_mm3"],
        ),
        "menisci": menisci,
        "model": {
            "bodies": count("bodies"),
            "fibres": count("fibres"),
            "contacts": count("contacts"),
        },
    })
}

/// The first place `got` differs from `golden` beyond 1e-6 + 1e-9 × |golden| (integers and
/// keys exactly), as its path and both values.
fn json_difference(
    path: &str,
    got: &serde_json::Value,
    golden: &serde_json::Value,
) -> Option<String> {
    use serde_json::Value;
    match (got, golden) {
        (Value::Object(a), Value::Object(b)) => {
            if a.keys().ne(b.keys()) {
                return Some(format!(
                    "{path}: keys {:?}, golden {:?}",
                    a.keys(),
                    b.keys()
                ));
            }
            a.iter()
                .find_map(|(k, v)| json_difference(&format!("{path}.{k}"), v, &b[k]))
        }
        (Value::Array(a), Value::Array(b)) if a.len() == b.len() => a
            .iter()
            .zip(b)
            .enumerate()
            .find_map(|(i, (x, y))| json_difference(&format!("{path}[{i}]"), x, y)),
        (Value::Number(a), Value::Number(b)) if a.is_f64() || b.is_f64() => {
            let (x, y) = (a.as_f64().unwrap(), b.as_f64().unwrap());
            ((x - y).abs() > 1e-6 + 1e-9 * y.abs()).then(|| format!("{path}: {x}, golden {y}"))
        }
        (a, b) => (a != b).then(|| format!("{path}: {a}, golden {b}")),
    }
}

/// A run's outputs in `out` against `fixtures/golden/<name>/`, or, with `KNEEPREP_BLESS=1`,
/// copied there.
fn holds_to_its_golden_outputs(out: &std::path::Path, name: &str) {
    let golden_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/golden")
        .join(name);
    let stages = stage_summary(out);
    if std::env::var("KNEEPREP_BLESS").as_deref() == Ok("1") {
        std::fs::create_dir_all(&golden_dir).unwrap();
        for file in GOLDEN_FILES {
            std::fs::copy(out.join(file), golden_dir.join(file)).unwrap();
        }
        let text = serde_json::to_string_pretty(&stages).unwrap() + "\n";
        std::fs::write(golden_dir.join("stages.json"), text).unwrap();
        eprintln!("blessed: {}", golden_dir.display());
        return;
    }
    let golden_stages: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(golden_dir.join("stages.json")).unwrap())
            .unwrap();
    let failures: Vec<String> = json_difference("stages.json", &stages, &golden_stages)
        .into_iter()
        .chain(GOLDEN_FILES.iter().filter_map(|file| {
            let got = std::fs::read_to_string(out.join(file)).unwrap();
            let golden = std::fs::read_to_string(golden_dir.join(file))
                .unwrap_or_else(|e| panic!("{}: {e}", golden_dir.join(file).display()));
            golden_difference(file, &got, &golden).map(|(column, row, v, e)| {
                format!("{file}: {column} at data row {row} is {v}, golden {e}")
            })
        }))
        .collect();
    assert!(
        failures.is_empty(),
        "{name}: outputs moved beyond the golden tolerances (KNEEPREP_BLESS=1 to accept):\n{}",
        failures.join("\n")
    );
}

/// The demo phantom at 0.7 mm, right knee, as this file's other tests run it.
#[test]
fn the_demo_phantom_gives_its_golden_outputs() {
    holds_to_its_golden_outputs(&run().out, "phantom_0p7mm");
}

#[test]
fn a_golden_comparison_fails_on_a_moved_value_and_a_new_column() {
    let golden = "flexion_deg,internal_deg,anterior_mm\n0,1.000000,2.000000\n1,1.500000,2.500000\n";
    assert!(golden_difference("kinematics.csv", golden, golden).is_none());
    let within = golden.replace("1.500000", "1.515000");
    assert!(golden_difference("kinematics.csv", &within, golden).is_none());
    let moved = golden.replace("2.500000", "2.520000");
    let (column, row, value, expected) =
        golden_difference("kinematics.csv", &moved, golden).unwrap();
    assert_eq!(
        (column.as_str(), row, value, expected),
        ("anterior_mm", 2, 2.52, 2.5)
    );
    let forces = "flexion_deg,ACL_N\n0,100.000000\n";
    assert!(golden_difference(
        "ligament_forces.csv",
        &forces.replace("100.0", "100.9"),
        forces
    )
    .is_none());
    assert!(golden_difference(
        "ligament_forces.csv",
        &forces.replace("100.0", "101.2"),
        forces
    )
    .is_some());
    let stages =
        serde_json::json!({"meshes": {"femur": {"triangles": 104200, "volume_mm3": 109000.0}}});
    assert!(json_difference("s", &stages, &stages).is_none());
    let mut moved = stages.clone();
    moved["meshes"]["femur"]["volume_mm3"] = serde_json::json!(109000.001);
    assert_eq!(
        json_difference("s", &moved, &stages).as_deref(),
        Some("s.meshes.femur.volume_mm3: 109000.001, golden 109000")
    );
    moved = stages.clone();
    moved["meshes"]["femur"]["triangles"] = serde_json::json!(104201);
    assert!(json_difference("s", &moved, &stages).is_some());
    let renamed = golden.replace("anterior_mm", "posterior_mm");
    let header = std::panic::catch_unwind(|| golden_difference("kinematics.csv", &renamed, golden));
    assert!(header.is_err(), "a changed header must fail");
}

/// Rebuild the calibrated system of the run for the solver-level tests.
fn calibrated_system() -> (System, kneeprep::simulate::system::Configuration) {
    let r = run();
    calibrated(&r.stage.model, &r.stage.geometry)
}

/// `model` assessed and calibrated — every group within ±0.05 N of its target — with the
/// equilibrium the calibration ended in.
fn calibrated(
    model: &kneeprep::model::KneeModel,
    geometry: &kneeprep::model::ModelGeometry,
) -> (System, kneeprep::simulate::system::Configuration) {
    let mut system = System::new(model, geometry).unwrap();
    let statics = statics::StaticsOptions::default();
    let a = assessment::assess(&mut system, &statics, 10.0).unwrap();
    let c = calibration::calibrate(
        &mut system,
        a.settled.as_ref().unwrap(),
        &statics,
        &Default::default(),
    )
    .unwrap();
    assert!(c.converged, "{:?}", c.groups);
    for g in &c.groups {
        assert!((g.achieved_n - g.target_n).abs() <= 0.05, "{g:?}");
    }
    system.set_slack_lengths(&c.slack_lengths_mm);
    (system, c.equilibrium.unwrap().configuration)
}

fn sweep_to(
    system: &System,
    start: &kneeprep::simulate::system::Configuration,
    to_deg: f64,
    step_deg: f64,
    statics: &statics::StaticsOptions,
) -> Result<Vec<flexion::FlexionRow>, flexion::FlexionError> {
    flexion::sweep(
        system,
        start,
        &flexion::Sweep {
            flexion_max_deg: to_deg,
            output_step_deg: step_deg,
            increment_deg: step_deg,
            max_halvings: 6,
            rate_deg_per_s: 1.35,
            wedge_damping: Some(3.0),
            statics,
        },
        &|_| {},
    )
}

/// The demo knee's model rebuilt from its coords stage with other `[model]` options.
fn rebuilt(
    options: &kneeprep::model::options::ModelOptions,
) -> (kneeprep::model::KneeModel, kneeprep::model::ModelGeometry) {
    let r = run();
    let coords = &r.stage.coords;
    let input = kneeprep::model::ModelInput {
        specimen: &r.pipeline.specimen.name,
        side: r.pipeline.specimen.side,
        parts: &coords.femcs_parts,
        menisci: &coords.cuts.menisci,
        fibres: coords.fibres_femcs.as_deref().unwrap(),
        femcs_from_tibcs: coords.femur.frame_from_scanner() * coords.tibia.scanner_from_frame(),
        part_dir: "model",
    };
    kneeprep::model::build(&input, options).unwrap()
}

/// `[model] resected_structures = ["ACL"]`: the model leaves out the ACL's six fibres and
/// its calibration group, the other nine groups still meet their targets, and under a 50 N
/// anterior pull on the tibia — a drawer test — the ACL-deficient knee translates farther
/// anteriorly than the intact one, at extension and at 30° (a Lachman test). Measured:
/// 3.7 → 10.0 mm at extension, 10.0 → 17.7 mm at 30°. Resecting both parts of the sMCL takes
/// its wrapping spheres and their springs out too.
#[test]
fn an_acl_deficient_knee_gives_way_to_an_anterior_drawer() {
    use kneeprep::model::options::{LoadOptions, ModelOptions};
    let r = run();
    let drawer = ModelOptions {
        loads: LoadOptions {
            anterior_n: 50.0,
            ..r.pipeline.model.loads.clone()
        },
        ..r.pipeline.model.clone()
    };
    let deficient = ModelOptions {
        resected_structures: vec!["ACL".into()],
        ..drawer.clone()
    };
    let anterior_at = |options: &ModelOptions| {
        let (model, geometry) = rebuilt(options);
        let (system, start) = calibrated(&model, &geometry);
        let rows = sweep_to(&system, &start, 30.0, 1.0, &Default::default()).unwrap();
        let at = |deg: f64| {
            rows.iter()
                .find(|row| (row.flexion_deg - deg).abs() < 1e-9)
                .unwrap()
                .coordinates
                .anterior_mm
        };
        (model, [at(0.0), at(30.0)])
    };
    let (intact_model, intact) = anterior_at(&drawer);
    let (model, without_acl) = anterior_at(&deficient);
    eprintln!(
        "anterior translation under 50 N at 0° and 30°: intact {intact:.2?} mm, ACL resected {without_acl:.2?} mm"
    );
    assert_eq!(model.resected_structures, ["ACL"]);
    assert_eq!(model.fibres.len(), intact_model.fibres.len() - 6);
    assert!(model.fibres.iter().all(|f| f.structure != "ACL"));
    assert_eq!(model.calibration_groups.len(), 9);
    assert_eq!(intact_model.calibration_groups.len(), 10);
    assert!(model.calibration_groups.iter().all(|g| g.name != "ACL"));
    kneeprep::model::validate::validate(&model).unwrap();
    assert!(kneeprep::report::model_report::markdown(&model)
        .contains("Resected, left out of the model with their calibration groups: ACL."));
    for (angle, (a, b)) in ["0°", "30°"].iter().zip(intact.iter().zip(&without_acl)) {
        assert!(
            b - a > 2.0,
            "{angle}: {b:.2} mm without the ACL vs {a:.2} mm intact"
        );
    }

    let (no_smcl, _) = rebuilt(&ModelOptions {
        resected_structures: vec!["sMCL_Prox".into(), "sMCL_Dist".into()],
        ..r.pipeline.model.clone()
    });
    assert!(no_smcl
        .bodies
        .iter()
        .all(|b| !b.name.starts_with("smcl_sphere")));
    assert!(no_smcl.springs.is_empty());
    assert_eq!(no_smcl.fibres.len(), intact_model.fibres.len() - 6);
    let (no_proximal, _) = rebuilt(&ModelOptions {
        resected_structures: vec!["sMCL_Prox".into()],
        ..r.pipeline.model.clone()
    });
    assert_eq!(no_proximal.springs.len(), intact_model.springs.len());
    assert!(no_proximal
        .fibres
        .iter()
        .filter(|f| f.structure == "sMCL_Dist")
        .all(|f| f.ends.iter().any(|e| e.body.starts_with("smcl_sphere"))));
}

#[test]
fn halving_the_increment_changes_the_kinematics_by_less_than_01_deg_and_005_mm() {
    let (system, start) = calibrated_system();
    let statics = statics::StaticsOptions::default();
    let full = sweep_to(&system, &start, 30.0, 1.0, &statics).unwrap();
    let half = sweep_to(&system, &start, 30.0, 0.5, &statics).unwrap();
    let (worst_deg, worst_mm, _) = differences(&system, &full, &half, 0.0..=30.0);
    eprintln!("1° vs 0.5° increments, 0–30°: {worst_deg:.4}°, {worst_mm:.4} mm");
    assert!(worst_deg < 0.1 && worst_mm < 0.05);
}

#[test]
fn the_same_on_one_thread_as_on_two() {
    let (system, start) = calibrated_system();
    let statics = statics::StaticsOptions::default();
    let two = sweep_to(&system, &start, 5.0, 1.0, &statics).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let one = pool
        .install(|| sweep_to(&system, &start, 5.0, 1.0, &statics))
        .unwrap();
    for (a, b) in one.iter().zip(&two) {
        assert_eq!(a.configuration, b.configuration, "{}°", a.flexion_deg);
    }
}

#[test]
fn a_step_that_cannot_converge_is_an_error_naming_the_angle() {
    let (system, start) = calibrated_system();
    let statics = statics::StaticsOptions {
        max_iterations: 1,
        force_tolerance_n: 1e-9,
        moment_tolerance_n_mm: 1e-9,
        noise_floor_factor: 1.0,
        ..Default::default()
    };
    let err = flexion::sweep(
        &system,
        &start,
        &flexion::Sweep {
            flexion_max_deg: 10.0,
            output_step_deg: 1.0,
            increment_deg: 1.0,
            max_halvings: 1,
            rate_deg_per_s: 1.35,
            wedge_damping: Some(1.0),
            statics: &statics,
        },
        &|_| {},
    )
    .unwrap_err();
    let text = err.to_string();
    // One iteration cannot meet these tolerances, so the settle at extension fails first: it
    // flexes nothing, and the message says what was being solved instead of an increment.
    assert!(text.contains("did not converge at 0.000°"), "{text}");
    assert!(
        text.contains("settling the tibia in its five degrees of freedom at extension)"),
        "{text}"
    );
    assert_eq!(err.increment_deg, None);
    assert!(text.contains("largest forces"), "{text}");
}

/// With tolerances below the contact force's granularity no solve converges: Newton cuts the
/// residual until it reaches that noise, then creeps. A solve whose caller can retry it with
/// a shorter step gives up there; one that cannot keeps trying to the end. Not every start
/// creeps to the iteration limit — from some, every variant ends early where no step reduces
/// the residual any more (the demo at 1° and 2°: 30–38 iterations) — so the test takes the
/// first flexion of 1°, 2°, 3°, 5° and 10° from which the patient solve creeps to the limit.
/// Measured: at 3°, 40 iterations (the limit) against 7, and 40 with the stall rule off.
#[test]
fn a_retriable_step_gives_up_once_it_stalls() {
    use kneeprep::simulate::system::TibiaFreedom;
    let (system, start) = calibrated_system();
    let unreachable = statics::StaticsOptions {
        force_tolerance_n: 1e-9,
        moment_tolerance_n_mm: 1e-9,
        noise_floor_factor: 1.0,
        ..Default::default()
    };
    let never = statics::StaticsOptions {
        stall_iterations: 0,
        ..unreachable.clone()
    };
    let solve = |flexion_deg: f64, options: &statics::StaticsOptions, retriable: bool| {
        let mut guess = start.clone();
        guess.flexion_rad = flexion_deg.to_radians();
        statics::solve_with_step(
            &system,
            &guess,
            TibiaFreedom::Five,
            options,
            None,
            None,
            retriable,
        )
        .unwrap_err()
    };
    let (flexion_deg, patient) = [1.0, 2.0, 3.0, 5.0, 10.0]
        .into_iter()
        .map(|deg| (deg, solve(deg, &unreachable, false)))
        .find(|(_, patient)| patient.iterations == unreachable.max_iterations)
        .expect("a start from which the patient solve creeps to the iteration limit");
    let retriable = solve(flexion_deg, &unreachable, true);
    let without_the_rule = solve(flexion_deg, &never, true);
    eprintln!(
        "unreachable tolerances at {flexion_deg}°: {} iterations, {} evaluations; retriable {} \
         and {}; with the stall rule off {}",
        patient.iterations,
        patient.evaluations,
        retriable.iterations,
        retriable.evaluations,
        without_the_rule.iterations
    );
    assert!(retriable.iterations < patient.iterations);
    assert!(retriable.evaluations < patient.evaluations);
    // Three accepted iterations without halving the merit, after at least the first one.
    assert!(retriable.iterations >= unreachable.stall_iterations);
    assert!(without_the_rule.iterations > retriable.iterations);
}

#[test]
fn unreachable_targets_are_reported_by_group() {
    let r = run();
    let mut system = System::new(&r.stage.model, &r.stage.geometry).unwrap();
    let statics = statics::StaticsOptions::default();
    let a = assessment::assess(&mut system, &statics, 10.0).unwrap();
    let c = calibration::calibrate(
        &mut system,
        a.settled.as_ref().unwrap(),
        &statics,
        &calibration::CalibrationOptions {
            max_percent: 0.5,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(!c.converged);
    let missed: Vec<&str> = c
        .groups
        .iter()
        .filter(|g| !g.met)
        .map(|g| g.group.as_str())
        .collect();
    assert!(missed.contains(&"ACL"), "{missed:?}");
    for g in c.groups.iter().filter(|g| !g.met) {
        assert!(g.percent.abs() <= 0.5 + 1e-12);
    }
}

/// Needs ../shared/data: the lenhart2015 knee (0.4 mm map, its landmarks and insertions)
/// through `all --then-simulate`, 0–130°; the outputs go to the test log.
#[test]
fn lenhart2015_flexes_from_0_to_130_degrees() {
    let Some(_) = common::shared_data() else {
        return;
    };
    let Built {
        path,
        pipeline,
        out,
        stage,
        sim,
        model_s,
        simulation_s,
    } = build_and_simulate("lenhart2015.toml", "simulation-lenhart");
    assert!(sim.calibration.converged);
    // No meniscal pair is left over the limit; a tibiofemoral one may be, bearing the
    // compression (the lateral one carries 10.18 N), and the assessment says so.
    for (p, c) in sim.assessment.pairs.iter().zip(&stage.model.contacts) {
        if p.over_limit {
            eprintln!("assessment: {} {:.2} N", p.pair, p.force_after_n);
            assert_eq!(
                c.kind,
                kneeprep::model::ContactKind::Tibiofemoral,
                "{}",
                p.pair
            );
            assert!(
                sim.assessment
                    .actions
                    .iter()
                    .any(|a| a.starts_with(&p.pair) && a.contains("compression")),
                "{:?}",
                sim.assessment.actions
            );
        }
    }
    // A settle stalled at the noise floor moved the medial meniscus 0.7 mm once (see README).
    assert!(
        !sim.assessment.noise_limited,
        "the extension settle converged"
    );
    for g in &sim.calibration.groups {
        eprintln!(
            "calibration {}: {:.3} N at x = {:.2} %",
            g.group, g.achieved_n, g.percent
        );
        assert!((g.achieved_n - g.target_n).abs() <= 0.05);
    }
    assert_eq!(sim.rows.len(), 131);
    // 2293 while a solve stuck on a jump of a meniscus wedge's contact force (118–120°) kept
    // "accepting" steps of 1e-15 mm at μ ≈ 1e15 N/mm to the iteration limit; 1690 since such a
    // step counts as no progress, 1936 with the contact force continuous as patches join, 1797
    // since μ stops at 1000 N/mm, 1850 with the banded linear solve, 1420 since a retriable
    // solve gives up once it stalls and climbs μ by full steps alone, 1270 with the meshes in
    // the single precision of their STL files (the path within 0.09° and 0.016 mm of before):
    // the count at the snap of the medial meniscus (119–120°) moves by tens with the last
    // digits of the Newton steps.
    // The medial meniscus's snap at 119–120° is passed by halving the increment: the row says
    // which steps failed on the way and why.
    for row in &sim.rows {
        retried_steps_are_where_the_increment_was_halved(row, 0.5);
        for e in &row.retried {
            eprintln!(
                "retried at {:.4}° in {:.4}°: largest at {}; {}",
                e.angle_deg,
                e.increment_deg.expect("a retried step has an increment"),
                e.worst,
                e.dominant.join(", ")
            );
        }
    }
    assert!(!sim.rows[120].retried.is_empty());
    let evaluations: usize = sim.rows.iter().map(|r| r.evaluations).sum();
    assert!(evaluations < 1500, "{evaluations} evaluations");
    // The issue asks for this knee's outputs in the test log, passing or not.
    let file = |name: &str| std::fs::read_to_string(out.join(name)).unwrap();
    common::to_test_log(&format!(
        "\n== lenhart2015 passive flexion (tests/simulation.rs): model {model_s:.1} s, \
         simulation {simulation_s:.1} s, {evaluations} evaluations of the system\n\
         -- kinematics.csv\n{}-- ligament_forces.csv\n{}-- contact_forces.csv\n{}\
         -- sanity.json\n{}\n== end of lenhart2015\n",
        file("kinematics.csv"),
        file("ligament_forces.csv"),
        file("contact_forces.csv"),
        serde_json::to_string_pretty(&sim.sanity).unwrap()
    ));
    assert!(sim.sanity.max_cartilage_penetration_mm <= 1.5);
    let met = |name: &str| sim.sanity.checks.iter().any(|c| c.check == name && c.met);
    assert!(met("cartilage penetration") && met("slack-length calibration"));
    // The femur's bone never bears on the tibia's (measured: the bone guard carries 0 N).
    assert!(met("bone on bone") && sim.sanity.bone_on_bone.is_none());
    assert_eq!(sim.sanity.capsule_above_31_n, Some(0.0));
    // Both menisci carried back with the condyles, as in natural knees: measured 2026-12-21,
    // by 90° the medial one 4.9 mm and the lateral one 5.8 mm posteriorly.
    for change in [
        sim.sanity.medial_meniscus_anterior_change_0_90_mm,
        sim.sanity.lateral_meniscus_anterior_change_0_90_mm,
    ] {
        assert!(change.unwrap() < -3.0, "{change:?} mm");
    }
    passive_flexion_tracks_the_measured_passive_trial(&out);
    fibres_lengthen_as_along_the_measured_passive_trial(&out);
    holds_to_its_golden_outputs(&out, "lenhart2015");
    flexes_about_the_source_models_knee_axis(&out, &sim);
    with_the_source_models_cruciate_slack_lengths(&pipeline, &path, &stage, &sim);
    with_the_acl_resected(&pipeline, &path, &stage, &sim);
    with_the_condyle_spheres_axis(&pipeline, &sim);
    halving_the_increment_changes_the_lenhart2015_path_by_less_than_01_deg_and_005_mm(
        &pipeline, &stage, &sim,
    );
}

/// The line the simulated knee flexes about over 0–90° (`sanity.json`'s first
/// `flexion_axes`) against two axes: FemCS Y, the protocol's flexion axis from this knee's
/// landmarks, and the knee flexion axis of the OpenSim model the knee comes from
/// (femur_distal_r Z, about which the dataset's knee coordinates measure flexion; the label
/// map's R). Measured: 16.4° from FemCS Y, 5.7° from the OpenSim axis, the two 11.2° apart
/// — the Grood–Suntay rotation and varus read that tilt.
fn flexes_about_the_source_models_knee_axis(run: &std::path::Path, sim: &SimulationRun) {
    let frames: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("frames.json")).unwrap()).unwrap();
    // FemCS axes in scanner coordinates; the label map's R axis written in FemCS.
    let axis = |name: &str| frames["femur"][name][0].as_f64().unwrap();
    let r_in_femcs = nalgebra::Vector3::new(axis("x"), axis("y"), axis("z"));
    let flexed = &sim.sanity.flexion_axes[0];
    assert_eq!((flexed.from_deg, flexed.to_deg), (0.0, 90.0));
    let line = nalgebra::Vector3::new(flexed.x, flexed.y, flexed.z);
    let between = |a: &nalgebra::Vector3<f64>, b: &nalgebra::Vector3<f64>| {
        a.dot(b).abs().min(1.0).acos().to_degrees()
    };
    let from_source = between(&line, &r_in_femcs);
    let frames_apart = between(&nalgebra::Vector3::y(), &r_in_femcs);
    eprintln!(
        "lenhart2015 flexes 0–90° about a line {:.1}° from FemCS Y and {from_source:.1}° from \
         the OpenSim model's knee axis, which lies {frames_apart:.1}° from FemCS Y",
        flexed.tilt_deg
    );
    assert!(from_source < 8.0, "{from_source:.1}°");
    assert!(flexed.tilt_deg > 12.0 && frames_apart > 9.0);
}

/// The cruciates with the slack lengths of the OpenSim model the knee comes from (JAM
/// lenhart2015, `knee_model_groundtruth.json`, for the fibre each insertion was taken from),
/// fixed by `[model.fixed_slack_length_mm]`, the other eight groups calibrated: the ACL and
/// PCL carry far less in flexion than with the protocol's extension targets, and the path
/// hardly moves. Measured: ACL 3.9 N at extension, 22.2 N at 90° (protocol targets:
/// 101.2 N); PCL 90.2 N at 90° (203.0 N); internal rotation by 90° −13.1° (−15.1°).
fn with_the_source_models_cruciate_slack_lengths(
    pipeline: &Pipeline,
    path: &std::path::Path,
    stage: &ModelStage,
    calibrated: &SimulationRun,
) {
    let knee = common::shared_data().unwrap().join("knees/lenhart2015");
    let truth: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(knee.join("model/knee_model_groundtruth.json")).unwrap(),
    )
    .unwrap();
    let jam_slack_mm = |name: &str| {
        truth["lenhart2015"]["ligaments"]
            .as_array()
            .unwrap()
            .iter()
            .find(|l| l["name"] == name)
            .map(|l| 1000.0 * l["slack_length_m"].as_f64().unwrap())
            .unwrap()
    };
    let mut fixed = pipeline.clone();
    for line in std::fs::read_to_string(knee.join("insertions.csv"))
        .unwrap()
        .lines()
    {
        let fields: Vec<&str> = line.split(',').collect();
        let (fibre, source) = (fields[0], fields[5]);
        let Some(jam) = source.strip_prefix("smith2019:") else {
            continue;
        };
        let jam = jam.split_whitespace().next().unwrap();
        if fibre.starts_with("ACL_") || fibre.starts_with("PCL_") {
            fixed
                .model
                .fixed_slack_length_mm
                .entry(fibre.to_string())
                .or_insert_with(|| jam_slack_mm(jam));
        }
    }
    assert_eq!(fixed.model.fixed_slack_length_mm.len(), 13);
    // What is compared lies within 90°.
    fixed.simulate.flexion_max_deg = 90.0;
    let sim = model_variant_then_simulate(
        &fixed,
        path,
        stage,
        &common::temp_dir("simulation-lenhart-jam-slack"),
    );
    assert!(sim.calibration.converged && sim.calibration.groups.len() == 8);
    let force = |run: &SimulationRun, structure: &str, deg: usize| {
        flexion::structure_forces(&run.system, &run.rows[deg].evaluation)
            .into_iter()
            .find(|(n, _)| n == structure)
            .unwrap()
            .1
    };
    let internal = |run: &SimulationRun| {
        (run.rows[90].coordinates.internal_rad - run.rows[0].coordinates.internal_rad).to_degrees()
    };
    eprintln!(
        "lenhart2015 with JAM's cruciate slack lengths: ACL {:.1} N at 0°, {:.1} N at 90° \
         ({:.1} N calibrated); PCL {:.1} N at 90° ({:.1} N); internal rotation by 90° {:.1}° ({:.1}°)",
        force(&sim, "ACL", 0),
        force(&sim, "ACL", 90),
        force(calibrated, "ACL", 90),
        force(&sim, "PCL", 90),
        force(calibrated, "PCL", 90),
        internal(&sim),
        internal(calibrated)
    );
    assert!(
        force(&sim, "ACL", 0) < 10.0 && force(&sim, "ACL", 90) < 0.5 * force(calibrated, "ACL", 90)
    );
    assert!(force(&sim, "PCL", 90) < 0.6 * force(calibrated, "PCL", 90));
    assert!((internal(&sim) - internal(calibrated)).abs() < 4.0);
}

/// The ACL resected (`[model] resected_structures = ["ACL"]`): the other nine groups are
/// calibrated, the sweep completes 0–130°, and from extension to 90° the tibia rotates
/// externally far less than with the ACL — its tension in flexion drives most of the external
/// rotation. Measured: −3.6° by 90° (−15.1° with the ACL); the PCL carries 103 N at 90°
/// (203 N).
fn with_the_acl_resected(
    pipeline: &Pipeline,
    path: &std::path::Path,
    stage: &ModelStage,
    intact: &SimulationRun,
) {
    let mut resected = pipeline.clone();
    resected.model.resected_structures = vec!["ACL".into()];
    let sim = model_variant_then_simulate(
        &resected,
        path,
        stage,
        &common::temp_dir("simulation-lenhart-acl-resected"),
    );
    assert!(sim.calibration.converged && sim.calibration.groups.len() == 9);
    assert_eq!(sim.rows.last().unwrap().flexion_deg, 130.0);
    let internal = |run: &SimulationRun| {
        (run.rows[90].coordinates.internal_rad - run.rows[0].coordinates.internal_rad).to_degrees()
    };
    let pcl = |run: &SimulationRun| {
        flexion::structure_forces(&run.system, &run.rows[90].evaluation)
            .into_iter()
            .find(|(n, _)| n == "PCL")
            .unwrap()
            .1
    };
    eprintln!(
        "lenhart2015 with the ACL resected: internal rotation by 90° {:.1}° ({:.1}° with it), PCL at 90° {:.1} N ({:.1} N)",
        internal(&sim),
        internal(intact),
        pcl(&sim),
        pcl(intact)
    );
    assert!(
        internal(&sim) - internal(intact) > 8.0,
        "{:.1}° vs {:.1}°",
        internal(&sim),
        internal(intact)
    );
    assert!(sim.sanity.checks.iter().all(|c| c.check != "ACL force"));
}

/// FemCS Y through the condyles' sphere centres (`[frames.femur] flexion_axis =
/// "condyle_spheres"`), with the wedges damped twice as much (6 N·s/mm: at 3 the sweep stops
/// at the medial meniscus's snap at 119.9°): the knee flexes about a line much nearer FemCS Y,
/// and reads far less internal rotation and varus from extension to 90° than through the
/// TEA. Measured: 6.0° (16.4° through the TEA), −7.6° and +4.0° (−15.1° and +18.4°).
fn with_the_condyle_spheres_axis(pipeline: &Pipeline, through_tea: &SimulationRun) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("pipelines/lenhart2015_condyle_spheres.toml");
    let spheres = Pipeline::load(&path).unwrap();
    let mut expected = pipeline.clone();
    expected.specimen.name = "lenhart2015_condyle_spheres".into();
    expected.frames.femur.flexion_axis = kneeprep::frames::femur::FlexionAxis::CondyleSpheres;
    expected.simulate.wedge_damping_n_s_per_mm = 6.0;
    assert!(
        spheres == expected,
        "it differs from lenhart2015.toml in its name, flexion axis and wedge damping alone"
    );
    let (_, sim) = all_then_simulate(
        &spheres,
        &path,
        &common::temp_dir("simulation-lenhart-condyle-spheres"),
    );
    assert_eq!(sim.rows.len(), 131);
    let change = |run: &SimulationRun| {
        let (a, b) = (&run.rows[0].coordinates, &run.rows[90].coordinates);
        (
            (b.internal_rad - a.internal_rad).to_degrees(),
            (b.varus_rad - a.varus_rad).to_degrees(),
        )
    };
    let (tilt, tea_tilt) = (
        sim.sanity.flexion_axes[0].tilt_deg,
        through_tea.sanity.flexion_axes[0].tilt_deg,
    );
    let ((internal, varus), (tea_internal, tea_varus)) = (change(&sim), change(through_tea));
    eprintln!(
        "lenhart2015 with the condyle spheres' axis: flexes about a line {tilt:.1}° from FemCS Y \
         ({tea_tilt:.1}° through the TEA); by 90° internal {internal:+.1}° ({tea_internal:+.1}°), \
         varus {varus:+.1}° ({tea_varus:+.1}°)"
    );
    assert!(tilt < 0.5 * tea_tilt, "{tilt:.1}° vs {tea_tilt:.1}°");
    assert!(internal.abs() < 0.7 * tea_internal.abs() && varus.abs() < 0.5 * tea_varus.abs());
}

/// The whole 0–130° sweep again in half the increment (0.25°): measured 0.082° and 0.032 mm
/// at most (2026-12-22, the contact force continuous; 0.038° and 0.014 mm on 2026-12-15, 0.040°
/// and 0.016 mm before stalled solves gave up early), where the snap of the medial meniscus at 119° had moved the path by
/// 0.056 mm while joining contact patches made the force jump.
fn halving_the_increment_changes_the_lenhart2015_path_by_less_than_01_deg_and_005_mm(
    pipeline: &Pipeline,
    stage: &ModelStage,
    sim: &SimulationRun,
) {
    let mut half = pipeline.clone();
    half.simulate.increment_deg = pipeline.simulate.increment_deg / 2.0;
    let out = common::temp_dir("simulation-lenhart-half");
    let ui = Ui {
        quiet: true,
        verbose: false,
    };
    let halved =
        kneeprep::pipeline::simulate::run(&half, &stage.model, &stage.geometry, &out, false, &ui)
            .unwrap();
    let (worst_deg, worst_mm, _) = differences(&sim.system, &sim.rows, &halved.rows, 0.0..=130.0);
    eprintln!(
        "lenhart2015, {}° vs {}° increments: {worst_deg:.4}°, {worst_mm:.4} mm",
        pipeline.simulate.increment_deg, half.simulate.increment_deg,
    );
    assert_eq!(halved.rows.len(), sim.rows.len());
    assert!(worst_deg < 0.1 && worst_mm < 0.05);
}

/// The simulated path against this knee's own dynamic-MRI passive trial (9–46° of flexion),
/// both in the run's frames: `kneeprep kinematics`, then `kneeprep compare`. Measured
/// 2026-12-14 (0.5° increments): RMS 3.3° varus, 2.4° internal, 3.0 / 1.1 / 0.6 mm medial /
/// anterior / proximal; per 10° of flexion varus +2.0° measured vs +2.5° simulated, internal
/// −1.5° vs −1.1° (in these frames the measured knee rotates externally too), anterior +2.0
/// vs +2.4 mm.
fn passive_flexion_tracks_the_measured_passive_trial(run: &std::path::Path) {
    let knee = common::shared_data().unwrap().join("knees/lenhart2015");
    let bodies = common::lenhart_bodies(&knee, run);
    let measured = run.join("passive_trial.csv");
    let (code, stderr) = common::lenhart_trial_kinematics(
        &knee.join("experimental/dynamic_mri/passive_body_transformations.sto"),
        &run.join("frames.json"),
        &bodies,
        &measured,
    );
    assert_eq!(code, 0, "{stderr}");
    let (code, stdout, stderr) = common::kneeprep(&[
        "compare",
        measured.to_str().unwrap(),
        run.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    eprintln!("measured passive trial (A) vs simulated (B):\n{stdout}");
    // compare.csv: two `#` lines, the header, then coordinate,unit,rms,samples,trend_a,trend_b
    let table = std::fs::read_to_string(run.join("compare.csv")).unwrap();
    let rows: Vec<Vec<f64>> = table
        .lines()
        .skip(3)
        .map(|l| l.split(',').skip(2).map(|v| v.parse().unwrap()).collect())
        .collect();
    // (coordinate, largest RMS, largest trend difference per 10°; None: trend not compared)
    let bounds = [
        ("varus", 4.5, Some(1.0)),
        ("internal", 3.5, Some(1.0)),
        ("medial", 4.0, None),
        ("anterior", 2.0, Some(1.0)),
        ("proximal", 1.5, None),
    ];
    for ((name, rms_max, trend_max), row) in bounds.iter().zip(&rows) {
        let (rms, trend_measured, trend_simulated) = (row[0], row[2], row[3]);
        assert!(rms <= *rms_max, "{name}: RMS {rms} > {rms_max}");
        if let Some(trend_max) = trend_max {
            assert!(
                trend_measured * trend_simulated > 0.0
                    && (trend_measured - trend_simulated).abs() <= *trend_max,
                "{name}: per 10° measured {trend_measured}, simulated {trend_simulated}"
            );
        }
    }
}

/// Every fibre between the femur and the tibia, along the knee's own dynamic-MRI passive trial
/// (its measured bone poses, `insertions.csv` carried on the bones) and along the simulated
/// sweep (`fiber_lengths.csv`), over the Grood–Suntay flexion both cover in the run's frames:
/// the change in length as a fraction of the imaged length. Measured 2026-12-15: every fibre
/// within 3.0 percentage points but the ALL (+6.3: the simulation stretches it, the trial does
/// not), the cruciates within 2.0 (PCL_4 +9.2 both, ACL_1 +8.2 measured, +6.2 simulated): the
/// cruciates' tightening in flexion is the knee's own, given these insertions.
fn fibres_lengthen_as_along_the_measured_passive_trial(run: &std::path::Path) {
    use nalgebra::{Matrix4, Vector4};
    let knee = common::shared_data().unwrap().join("knees/lenhart2015");
    let trial = kneeprep::io::poses::read(
        &knee.join("experimental/dynamic_mri/passive_body_transformations.sto"),
    )
    .unwrap();
    let labels: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(knee.join("labels.json")).unwrap()).unwrap();
    // body (m) → scanner (mm), and the trial's body names
    let body = |mesh: &str, name: &str| {
        let rows: [[f64; 4]; 4] =
            serde_json::from_value(labels["mesh_to_world_mm"][mesh].clone()).unwrap();
        (
            Matrix4::from_fn(|r, c| rows[r][c]).try_inverse().unwrap(),
            name.to_string(),
        )
    };
    let bodies = [
        (
            "femur",
            body("lenhart2015-R-femur-bone.stl", "femur_distal_r"),
        ),
        (
            "tibia",
            body("lenhart2015-R-tibia-bone.stl", "tibia_proximal_r"),
        ),
    ];
    // Per fibre, its ends on those two bodies: (index into `bodies`, scanner point in mm).
    type Ends = Vec<(usize, Vector4<f64>)>;
    let mut ends: Vec<(String, Ends)> = vec![];
    for line in std::fs::read_to_string(knee.join("insertions.csv"))
        .unwrap()
        .lines()
        .skip(1)
    {
        let f: Vec<&str> = line.split(',').collect();
        let p = Vector4::new(
            f[2].parse().unwrap(),
            f[3].parse().unwrap(),
            f[4].parse().unwrap(),
            1.0,
        );
        if ends.last().is_none_or(|(name, _)| name != f[0]) {
            ends.push((f[0].to_string(), vec![]));
        }
        if let Some(b) = bodies.iter().position(|(name, _)| *name == f[1]) {
            ends.last_mut().unwrap().1.push((b, p));
        }
    }
    let measured_flexion = csv(&run.join("passive_trial.csv")).1;
    let simulated_flexion = csv(&run.join("kinematics.csv")).1;
    let (header, simulated) = csv(&run.join("fiber_lengths.csv"));
    let (lo, hi) = {
        let range = |rows: &[Vec<f64>]| {
            rows.iter()
                .map(|r| r[0])
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                    (a.min(x), b.max(x))
                })
        };
        let (m, s) = (range(&measured_flexion), range(&simulated_flexion));
        (m.0.max(s.0), m.1.min(s.1))
    };
    // Linear interpolation of (flexion, length) at `x`, the samples sorted by flexion.
    let at = |mut samples: Vec<(f64, f64)>, x: f64| {
        samples.sort_by(|a, b| a.0.total_cmp(&b.0));
        let k = samples
            .partition_point(|s| s.0 < x)
            .clamp(1, samples.len() - 1);
        let ((x0, y0), (x1, y1)) = (samples[k - 1], samples[k]);
        y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    };
    let mut differences = vec![];
    for (fibre, points) in &ends {
        let [(b0, p0), (b1, p1)] = points[..] else {
            continue;
        };
        if b0 == b1 {
            continue;
        }
        let imaged = (p0 - p1).norm();
        let measured: Vec<(f64, f64)> = trial
            .iter()
            .zip(&measured_flexion)
            .map(|(row, flexion)| {
                let world = |b: usize, p: &Vector4<f64>| {
                    let (body_from_scanner, name) = &bodies[b].1;
                    row.poses[name] * body_from_scanner * p
                };
                (
                    flexion[0],
                    (world(b0, &p0) - world(b1, &p1)).norm() * 1000.0,
                )
            })
            .collect();
        let column = header
            .iter()
            .position(|h| *h == format!("{fibre}_mm"))
            .unwrap();
        let simulated: Vec<(f64, f64)> = simulated_flexion
            .iter()
            .zip(&simulated)
            .map(|(k, l)| (k[0], l[column]))
            .collect();
        let change =
            |samples: Vec<(f64, f64)>| (at(samples.clone(), hi) - at(samples, lo)) / imaged;
        let (m, s) = (change(measured), change(simulated));
        eprintln!(
            "{fibre}: length change over {lo:.1}°–{hi:.1}° measured {:+.1} %, simulated {:+.1} %",
            100.0 * m,
            100.0 * s
        );
        if fibre.starts_with("ACL") || fibre.starts_with("PCL") {
            assert!(
                (s - m).abs() <= 0.025,
                "{fibre}: {m} measured, {s} simulated"
            );
        }
        differences.push((s - m).abs());
    }
    differences.sort_by(f64::total_cmp);
    assert!(differences.len() >= 25, "{} fibres", differences.len());
    let median = differences[differences.len() / 2];
    assert!(median <= 0.02, "median difference {median}");
}

fn dynamic_to(
    system: &System,
    start: &kneeprep::simulate::system::Configuration,
    to_deg: f64,
    error_tolerance: f64,
) -> Vec<flexion::FlexionRow> {
    dynamics::sweep(
        system,
        start,
        &flexion::Sweep {
            flexion_max_deg: to_deg,
            output_step_deg: 1.0,
            increment_deg: 1.0,
            max_halvings: 6,
            rate_deg_per_s: 1.35,
            wedge_damping: Some(3.0),
            statics: &statics::StaticsOptions::default(),
        },
        &dynamics::DynamicOptions {
            error_tolerance,
            ..Default::default()
        },
        &|_| {},
    )
    .unwrap()
}

/// Largest differences between two sweeps at their shared angles: (deg, mm) of the
/// kinematics, and for the ligament structures the worst (excess over max(5 %, 1 N), angle,
/// structure, a, b).
fn differences(
    system: &System,
    a: &[flexion::FlexionRow],
    b: &[flexion::FlexionRow],
    angles: std::ops::RangeInclusive<f64>,
) -> (f64, f64, (f64, f64, String, f64, f64)) {
    let (mut deg, mut mm) = (0.0f64, 0.0f64);
    let mut force = (f64::NEG_INFINITY, 0.0, String::new(), 0.0, 0.0);
    for x in a.iter().filter(|x| angles.contains(&x.flexion_deg)) {
        let y = b
            .iter()
            .find(|y| (y.flexion_deg - x.flexion_deg).abs() < 1e-9)
            .unwrap();
        let (p, q) = (x.coordinates, y.coordinates);
        deg = deg
            .max((p.varus_rad - q.varus_rad).abs().to_degrees())
            .max((p.internal_rad - q.internal_rad).abs().to_degrees());
        mm = mm
            .max((p.medial_mm - q.medial_mm).abs())
            .max((p.anterior_mm - q.anterior_mm).abs())
            .max((p.proximal_mm - q.proximal_mm).abs());
        let fx = flexion::structure_forces(system, &x.evaluation);
        let fy = flexion::structure_forces(system, &y.evaluation);
        for ((name, f), (_, g)) in fx.iter().zip(&fy) {
            let excess = (f - g).abs() - (0.05 * f.abs()).max(1.0);
            if excess > force.0 {
                force = (excess, x.flexion_deg, name.clone(), *f, *g);
            }
        }
    }
    (deg, mm, force)
}

/// The dynamic method (BDF, protocol damping, the tibia's mass) against the quasi-static
/// run of the same calibrated demo model, over the whole range, with the issue's bounds:
/// kinematics within 0.5° and 0.2 mm, every structure within max(5 %, 1 N). Measured: 0.099°,
/// 0.037 mm; the largest force difference 0.31 N under its bound (LM horn, 6.63 vs 5.93 N at
/// 24°). (Before the phantom's tibia could run on cartilage at the back of the
/// condyles, its femur jammed on the tibial bone from about 100° and the two parted there.)
#[test]
fn the_dynamic_method_agrees_with_the_quasi_static_one() {
    let r = run();
    let system = &r.simulation.system;
    let quasi_static = &r.simulation.rows;
    let dynamic = dynamic_to(system, &quasi_static[0].configuration, 130.0, 1e-3);
    assert_eq!(dynamic.len(), quasi_static.len());
    let (deg, mm, force) = differences(system, quasi_static, &dynamic, 0.0..=130.0);
    eprintln!("dynamic vs quasi-static 0–130°: {deg:.3}°, {mm:.3} mm, worst force {force:?}");
    assert!(deg < 0.5 && mm < 0.2 && force.0 <= 0.0);
}

#[test]
fn halving_the_dynamic_error_tolerance_changes_the_kinematics_by_less_than_01_deg_and_005_mm() {
    let r = run();
    let system = &r.simulation.system;
    let start = &r.simulation.rows[0].configuration;
    let full = dynamic_to(system, start, 30.0, 1e-3);
    let half = dynamic_to(system, start, 30.0, 5e-4);
    let (deg, mm, _) = differences(system, &full, &half, 0.0..=30.0);
    eprintln!("dynamic error tolerance 1e-3 vs 5e-4, 0–30°: {deg:.4}°, {mm:.4} mm");
    assert!(deg < 0.1 && mm < 0.05);
}

/// A pipeline of `pipelines/` run in a temporary directory: its model built, then simulated,
/// and the seconds each took.
struct Built {
    path: PathBuf,
    pipeline: Pipeline,
    out: PathBuf,
    stage: ModelStage,
    sim: SimulationRun,
    model_s: f64,
    simulation_s: f64,
}

fn build_and_simulate(file: &str, dir: &str) -> Built {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("pipelines")
        .join(file);
    let pipeline = Pipeline::load(&path).unwrap();
    let out = common::temp_dir(dir);
    let ui = Ui {
        quiet: true,
        verbose: false,
    };
    let started = std::time::Instant::now();
    let stage = kneeprep::pipeline::model::run(&pipeline, &path, &out, &ui).unwrap();
    let model_s = started.elapsed().as_secs_f64();
    let started = std::time::Instant::now();
    let sim = kneeprep::pipeline::simulate::run(
        &pipeline,
        &stage.model,
        &stage.geometry,
        &out,
        false,
        &ui,
    )
    .unwrap();
    Built {
        simulation_s: started.elapsed().as_secs_f64(),
        model_s,
        sim,
        stage,
        out,
        pipeline,
        path,
    }
}

/// The rows of a kinematics CSV by femur rotation (its last column, whole degrees).
fn kinematics_by_angle(path: &std::path::Path) -> std::collections::BTreeMap<i64, Vec<f64>> {
    csv(path)
        .1
        .into_iter()
        .map(|mut row| {
            let angle = row.pop().unwrap();
            (angle.round() as i64, row)
        })
        .collect()
}

/// `pipelines/lenhart2015_grid0p6.toml`: the 0.4 mm map's surfaces extracted on a 0.6 mm grid
/// give fewer contact vertices, and the sweep reaches 130° in fewer evaluations (1025 measured
/// against the native surfaces' 1368; passive flexion 10.8 s against 32.7 s) along a path
/// within 0.5° and 0.7 mm of theirs (measured 0.37° and 0.55 mm, in medial translation near
/// 120°). Needs ../shared.
#[test]
fn lenhart2015_on_a_0p6_mm_grid_follows_the_native_path_in_fewer_evaluations() {
    let Some(_) = common::shared_data() else {
        return;
    };
    let Built {
        pipeline, out, sim, ..
    } = build_and_simulate("lenhart2015_grid0p6.toml", "simulation-lenhart-grid");
    assert_eq!(pipeline.mesh.grid_mm, 0.6);
    assert!(sim.calibration.converged);
    assert_eq!(sim.rows.len(), 131);
    let evaluations: usize = sim.rows.iter().map(|r| r.evaluations).sum();
    assert!(evaluations < 1200, "{evaluations} evaluations");
    let native = kinematics_by_angle(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("fixtures/golden/lenhart2015/kinematics.csv"),
    );
    let grid = kinematics_by_angle(&out.join("kinematics.csv"));
    let (mut deg, mut mm) = (0.0f64, 0.0f64);
    for (angle, g) in &grid {
        let n = &native[angle];
        for c in 1..6 {
            let d = (g[c] - n[c]).abs();
            if c < 3 {
                deg = deg.max(d);
            } else {
                mm = mm.max(d);
            }
        }
    }
    eprintln!("lenhart2015 on a 0.6 mm grid: {evaluations} evaluations, path within {deg:.3}° and {mm:.3} mm of the native surfaces'");
    assert!(deg < 0.5 && mm < 0.7, "{deg:.3}°, {mm:.3} mm");
}
