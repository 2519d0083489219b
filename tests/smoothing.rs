//! The smoothing recipe on analytic shapes: spikes and noise go, volume stays, thin shells
//! survive, and a recipe that must break the 4 % guard fails loudly.

mod common;

use kneeprep::mesh::{measure, topology, TriMesh};
use kneeprep::phantom;
use kneeprep::smooth::{smooth, Recipe, RelaxMethod, SmoothFailure};
use kneeprep::tissue::Tissue;
use nalgebra::{Point3, Vector3};

fn surface(spacing: f64, half: f64, inside: impl Fn(&Vector3<f64>) -> bool + Sync) -> TriMesh {
    let (dims, affine) = phantom::grid(
        Vector3::repeat(-half),
        Vector3::repeat(half),
        [spacing; 3],
        nalgebra::Rotation3::identity(),
        false,
    );
    let labels = phantom::voxelize(dims, affine, |p| u8::from(inside(&p.coords)));
    common::single_surface(&labels, Tissue::FemoralCartilage).mesh
}

/// (max, RMS) of |distance to the origin − r| over the vertices.
fn radial_error(mesh: &TriMesh, r: f64) -> (f64, f64) {
    let e: Vec<f64> = mesh
        .vertices
        .iter()
        .map(|p| (p.coords.norm() - r).abs())
        .collect();
    (
        e.iter().copied().fold(0.0, f64::max),
        (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt(),
    )
}

fn xorshift(state: &mut u64) -> f64 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    (*state % 1_000_000) as f64 / 1_000_000.0
}

#[test]
fn spikes_and_noise_are_removed_and_the_volume_kept() {
    let r = 10.0;
    let mut mesh = surface(0.5, 13.0, |p| p.norm() <= r);
    let (max_clean, rms_clean) = radial_error(&mesh, r);
    // ±0.05 mm radial noise on every vertex, and 12 single-vertex spikes of 1 mm, out and in.
    let mut state = 0x9e37_79b9_7f4a_7c15;
    for p in &mut mesh.vertices {
        let radial = p.coords.normalize();
        *p += radial * (xorshift(&mut state) - 0.5) * 0.1;
    }
    let step = mesh.vertices.len() / 12;
    for s in 0..12 {
        let p = &mut mesh.vertices[s * step];
        let sign = if s % 2 == 0 { 1.0 } else { -1.0 };
        *p += p.coords.normalize() * sign;
    }
    let (max_noisy, rms_noisy) = radial_error(&mesh, r);
    assert!(max_noisy > 0.9);

    let (smoothed, report) = smooth(&mesh, &Recipe::protocol(), 4.0, true).unwrap();
    let (max_after, rms_after) = radial_error(&smoothed, r);
    eprintln!("radial error: clean max {max_clean:.3} RMS {rms_clean:.3}; noisy max {max_noisy:.3} RMS {rms_noisy:.3}; smoothed max {max_after:.3} RMS {rms_after:.3} mm; volume {:+.3} %", report.volume_change_percent);
    assert_eq!(report.steps[0].step, "remove_spikes");
    assert!(
        report.steps[0].vertices_moved >= 12,
        "{:?}",
        report.steps[0]
    );
    assert_eq!(
        report.steps[0].vertices_moved, 12,
        "exactly the spikes move"
    );
    // Spikes gone: no vertex further from the sphere than the clean voxel surface already was
    // (0.22 mm, under half a voxel): what is left is the voxelisation, not a spike.
    assert!(
        max_after <= max_clean && max_after < 0.25,
        "max deviation {max_after:.3} mm"
    );
    // Noise reduced to below the clean voxel surface's own error.
    // (measured: 0.094 mm noisy → 0.049 mm, the clean voxel surface being 0.080 mm)
    assert!(
        rms_after < 0.6 * rms_noisy && rms_after < rms_clean,
        "RMS {rms_after:.4} mm"
    );
    assert!(report.volume_change_percent.abs() < 1.0);
    assert_eq!(report.spikes_remaining, 0);
    assert_eq!(report.self_intersections, Some(0));
    let truth = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    assert!((measure::signed_volume(&smoothed) - truth).abs() / truth < 0.01);
    // Smoothing takes off the voxel staircase: the area comes close to 4πr².
    let area = measure::area(&smoothed);
    let true_area = 4.0 * std::f64::consts::PI * r * r;
    assert!(
        (area - true_area).abs() / true_area < 0.01,
        "area {area:.1} vs {true_area:.1}"
    );
}

/// A cartilage-like cup 2 mm thick at 0.4 mm voxels.
fn cup() -> TriMesh {
    surface(0.4, 14.0, |p| {
        p.z <= 0.3 && p.norm() <= 12.0 && p.norm() > 10.0
    })
}

#[test]
fn a_2mm_shell_stays_closed_and_uncollapsed() {
    let raw = cup();
    let (smoothed, report) = smooth(&raw, &Recipe::protocol(), 4.0, true).unwrap();
    for step in &report.steps {
        assert!(step.volume_change_percent.abs() < 4.0, "{step:?}");
    }
    assert!(topology::check(&smoothed).is_closed_manifold());
    assert_eq!(report.self_intersections, Some(0));
    // Un-collapsed: the mid-shell radius (11 mm) stays inside and the thickness stays near 2 mm.
    let radii: Vec<f64> = smoothed
        .vertices
        .iter()
        .filter(|p| p.z < -3.0)
        .map(|p| p.coords.norm())
        .collect();
    let inner = radii.iter().copied().fold(f64::INFINITY, f64::min);
    let outer = radii.iter().copied().fold(0.0, f64::max);
    eprintln!(
        "cup after smoothing: radii {inner:.3}–{outer:.3} mm, volume {:+.3} %",
        report.volume_change_percent
    );
    assert!(
        inner > 9.75 && inner < 10.25 && outer > 11.75 && outer < 12.25,
        "{inner} {outer}"
    );
}

#[test]
fn plain_laplacian_breaks_the_guard_and_says_so() {
    let raw = cup();
    let recipe = Recipe {
        relax_method: RelaxMethod::Laplacian,
        relax_level: 50,
        ..Recipe::protocol()
    };
    match smooth(&raw, &recipe, 4.0, true) {
        Err(SmoothFailure::VolumeGuard {
            step,
            change_percent,
            limit,
        }) => {
            assert_eq!(step, "relax");
            assert!(change_percent < -4.0 && limit == 4.0);
        }
        other => panic!("expected the volume guard, got {other:?}"),
    }
    // The same level with Taubin stays inside the guard (measured −1.3 % after 100 pairs).
    let taubin = Recipe {
        relax_level: 50,
        ..Recipe::protocol()
    };
    let (_, report) = smooth(&raw, &taubin, 4.0, true).unwrap();
    assert!(
        report.volume_change_percent.abs() < 2.0,
        "{}",
        report.volume_change_percent
    );
}

#[test]
fn the_guard_fails_the_cli_run_naming_tissue_step_and_change() {
    let dir = common::temp_dir("smooth-guard");
    let volume = phantom::voxelize(
        [40, 40, 40],
        kneeprep::volume::affine(
            &nalgebra::Matrix3::from_diagonal_element(0.4),
            &Vector3::zeros(),
        ),
        |p| {
            let d = (p - Point3::new(8.0, 8.0, 8.0)).norm();
            u8::from(p.z < 8.0 && d <= 6.0 && d > 4.0)
        },
    );
    kneeprep::io::nifti::write_label_volume(&dir.join("cup.nii.gz"), &volume).unwrap();
    std::fs::write(
        dir.join("p.toml"),
        "[specimen]\nname = \"cup\"\nside = \"right\"\n[input]\nlabels = \"cup.nii.gz\"\n[input.tissues]\nfemoral_cartilage = 1\n[smooth.femoral_cartilage]\nrelax_method = \"laplacian\"\nrelax_level = 50\n",
    )
    .unwrap();
    let out = dir.join("out");
    let (code, _, stderr) = common::kneeprep(&[
        "segment-to-mesh",
        dir.join("p.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{stderr}");
    for needle in [
        "femoral_cartilage",
        "relax",
        "%",
        "max_volume_change_percent",
    ] {
        assert!(stderr.contains(needle), "{stderr}");
    }
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The demo at 0.8 mm on one worker thread and on two (`RAYON_NUM_THREADS`) writes the same
/// bytes: every file of the run — meshes, frames, model, the simulation's tables, JSON and
/// pictures — but for what names the run's own directory (`resolved.toml`'s paths and
/// `mesh_report.json`'s, compared without them) and the timings (`mesh_report.json`'s
/// `timings_s`, `timings.json`'s seconds, `report.html`).
#[test]
fn same_input_same_bytes_whatever_the_thread_count() {
    let dir = common::temp_dir("determinism");
    let mut outputs = Vec::new();
    for threads in ["1", "2"] {
        let out = dir.join(format!("t{threads}"));
        let status = std::process::Command::new(env!("CARGO_BIN_EXE_kneeprep"))
            .args([
                "--quiet",
                "demo",
                "--out",
                out.to_str().unwrap(),
                "--spacing-mm",
                "0.8",
            ])
            .env("RAYON_NUM_THREADS", threads)
            .status()
            .unwrap();
        assert!(status.success());
        outputs.push(out);
    }
    let files = common::files_under(&outputs[0]);
    assert_eq!(files, common::files_under(&outputs[1]));
    let bytes = |run: usize, name: &str| std::fs::read(outputs[run].join(name)).unwrap();
    let mut compared = 0;
    for name in &files {
        match name.as_str() {
            "report.html" => continue,
            "mesh_report.json" => {
                let report = |run: usize| {
                    let mut v: serde_json::Value =
                        serde_json::from_slice(&bytes(run, name)).unwrap();
                    v.as_object_mut().unwrap().remove("timings_s");
                    for input in v["inputs"].as_array_mut().unwrap() {
                        input.as_object_mut().unwrap().remove("path").unwrap();
                    }
                    v
                };
                assert_eq!(report(0), report(1));
            }
            // The same stages, in the same order; only the seconds differ.
            "timings.json" => {
                assert_eq!(
                    common::timed_stages(&bytes(0, name)),
                    common::timed_stages(&bytes(1, name))
                );
            }
            "resolved.toml" => {
                let text = |run: usize| {
                    String::from_utf8(bytes(run, name))
                        .unwrap()
                        .replace(outputs[run].to_str().unwrap(), "<run>")
                };
                assert_eq!(text(0), text(1));
            }
            _ => assert!(bytes(0, name) == bytes(1, name), "{name} differs"),
        }
        compared += 1;
    }
    for written in [
        "meshes/femur.stl",
        "model.json",
        "kinematics.csv",
        "fiber_forces.csv",
        "sanity.json",
        "plots/knee_poses.png",
    ] {
        assert!(files.iter().any(|f| f == written), "{written}");
    }
    assert!(compared > 100, "{compared} files");
    std::fs::remove_dir_all(&dir).unwrap();
}
