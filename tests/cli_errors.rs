//! Bad input exits with code 2 and one message naming the file and what was expected; no
//! panic, no partial output.

mod common;

use std::path::{Path, PathBuf};

use kneeprep::volume::Volume;
use nalgebra::{Matrix3, Vector3};

fn affine() -> nalgebra::Matrix4<f64> {
    kneeprep::volume::affine(&Matrix3::from_diagonal_element(0.5), &Vector3::zeros())
}

/// A 12³ label map with a cube of label 1.
fn good_labels() -> Volume<u8> {
    let mut v = Volume::filled([12, 12, 12], 0u8, affine());
    for k in 3..9 {
        for j in 3..9 {
            for i in 3..9 {
                let n = v.index(i, j, k);
                v.data[n] = 1;
            }
        }
    }
    v
}

fn pipeline(dir: &Path, labels: &str, tissues: &str) -> PathBuf {
    let path = dir.join("pipeline.toml");
    std::fs::write(
        &path,
        format!("[specimen]\nname = \"t\"\nside = \"left\"\n[input]\nlabels = \"{labels}\"\n[input.tissues]\n{tissues}\n"),
    )
    .unwrap();
    path
}

/// `kneeprep segment-to-mesh PIPELINE --out OUT`: (exit code, stdout, stderr).
fn segment_to_mesh(pipeline: &Path, out: &Path) -> (i32, String, String) {
    common::kneeprep(&[
        "segment-to-mesh",
        pipeline.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
}

/// Run segment-to-mesh and expect exit 2 with every `needle` in the message, and no output.
fn expect_bad_input(dir: &Path, labels: &str, tissues: &str, needles: &[&str]) {
    let p = pipeline(dir, labels, tissues);
    let out = dir.join("out");
    let (code, _, stderr) = segment_to_mesh(&p, &out);
    assert_eq!(code, 2, "{labels}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    for n in needles {
        assert!(
            stderr.contains(n),
            "{labels}: {stderr:?} should mention {n:?}"
        );
    }
    assert!(!out.exists(), "a failed run must write nothing");
}

fn write_raw_nii(path: &Path, patch: impl FnOnce(&mut Vec<u8>)) {
    kneeprep::io::nifti::write_label_volume(path, &good_labels()).unwrap();
    let mut bytes = std::fs::read(path).unwrap();
    patch(&mut bytes);
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn bad_inputs_exit_2_with_a_clear_message() {
    let dir = common::temp_dir("cli-errors");
    let femur = "femur = 1";

    kneeprep::io::nifti::write_label_volume(&dir.join("good.nii.gz"), &good_labels()).unwrap();
    let gz = std::fs::read(dir.join("good.nii.gz")).unwrap();
    std::fs::write(dir.join("truncated.nii.gz"), &gz[..gz.len() / 2]).unwrap();
    expect_bad_input(
        &dir,
        "truncated.nii.gz",
        femur,
        &["truncated.nii.gz", "gzip"],
    );

    write_raw_nii(&dir.join("magic.nii"), |b| {
        b[344..348].copy_from_slice(b"abc\0")
    });
    expect_bad_input(&dir, "magic.nii", femur, &["magic.nii", "magic", "n+1"]);

    write_raw_nii(&dir.join("zero.nii"), |b| {
        b[42..44].copy_from_slice(&0i16.to_le_bytes())
    });
    expect_bad_input(&dir, "zero.nii", femur, &["zero.nii", "dim[1] is 0"]);

    write_raw_nii(&dir.join("negative.nii"), |b| {
        b[44..46].copy_from_slice(&(-5i16).to_le_bytes())
    });
    write_raw_nii(&dir.join("huge.nii"), |b| {
        for axis in 0..3 {
            let at = 42 + 2 * axis;
            b[at..at + 2].copy_from_slice(&4000i16.to_le_bytes());
        }
    });
    expect_bad_input(
        &dir,
        "huge.nii",
        femur,
        &["huge.nii", "64000000000 voxels", "expected at most"],
    );
    expect_bad_input(
        &dir,
        "negative.nii",
        femur,
        &["negative.nii", "dim[2] is -5", "expected a positive size"],
    );

    let four_d = ndarray::Array4::<u8>::zeros((4, 4, 4, 2));
    ::nifti::writer::WriterOptions::new(dir.join("4d.nii"))
        .write_nifti(&four_d)
        .unwrap();
    expect_bad_input(
        &dir,
        "4d.nii",
        femur,
        &["4d.nii", "expected one 3-D volume"],
    );

    let floats = ndarray::Array3::<f32>::from_elem((4, 4, 4), 0.5);
    ::nifti::writer::WriterOptions::new(dir.join("float.nii"))
        .write_nifti(&floats)
        .unwrap();
    expect_bad_input(
        &dir,
        "float.nii",
        femur,
        &["float.nii", "0.5", "integer label"],
    );

    expect_bad_input(
        &dir,
        "good.nii.gz",
        "femur = 7",
        &["good.nii.gz", "femur = 7", "no voxel has label 7"],
    );
    expect_bad_input(
        &dir,
        "good.nii.gz",
        "femurr = 1",
        &["pipeline.toml", "femurr", "femur"],
    );
    expect_bad_input(
        &dir,
        "missing.nii.gz",
        femur,
        &["missing.nii.gz", "cannot read"],
    );
    expect_bad_input(
        &dir,
        "good.nii.gz",
        "femur = 1\ntibia = 1",
        &["pipeline.toml", "label 1"],
    );

    // One voxel blurs away below the half level: an input error, not "a bug".
    let mut speck = Volume::filled([12, 12, 12], 0u8, affine());
    let centre = speck.index(6, 6, 6);
    speck.data[centre] = 1;
    kneeprep::io::nifti::write_label_volume(&dir.join("speck.nii.gz"), &speck).unwrap();
    expect_bad_input(
        &dir,
        "speck.nii.gz",
        femur,
        &[
            "tissue femur",
            "no surface",
            "1 voxel(s)",
            "presmooth_sigma_voxels",
        ],
    );

    // A typo in a section name is an error too, not a silent default.
    let p = pipeline(&dir, "good.nii.gz", femur);
    let mut text = std::fs::read_to_string(&p).unwrap();
    text.push_str("[wrapp]\ngap_closing_mm = 2.0\n");
    std::fs::write(&p, text).unwrap();
    let (code, _, stderr) = segment_to_mesh(&p, &dir.join("o"));
    assert_eq!(code, 2);
    assert!(stderr.contains("wrapp"), "{stderr}");

    // An output directory that is a file.
    let p = pipeline(&dir, "good.nii.gz", femur);
    let file = dir.join("taken");
    std::fs::write(&file, b"mine").unwrap();
    let (code, _, stderr) = segment_to_mesh(&p, &file);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("taken") && stderr.contains("is a file, expected a directory"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(&file).unwrap(), b"mine");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every out-of-range key is refused before any work, its table and key named with the value
/// and what was expected — among them values that once ran (a negative proximal term, no
/// iterations), were silently wrong (a NaN margin, a sweep's end between two output steps)
/// or ran out of memory (1e-9 mm slices).
#[test]
fn out_of_range_keys_are_named_with_what_was_expected() {
    let dir = common::temp_dir("cli-ranges");
    kneeprep::io::nifti::write_label_volume(&dir.join("good.nii.gz"), &good_labels()).unwrap();
    let cases = [
        (
            "[frames.tibia]\nslice_step_mm = 1e-9",
            "[frames.tibia] slice_step_mm is 0.000000001, expected 0.05 to 5 mm",
        ),
        (
            "[frames.tibia]\ncut_margin_mm = nan",
            "[frames.tibia] cut_margin_mm is NaN",
        ),
        (
            "[frames.tibia]\nsearch_depth_mm = 0.1",
            "[frames.tibia] search_depth_mm is 0.1",
        ),
        (
            "[frames.femur]\nproximal_section_inset_mm = -1.0",
            "[frames.femur] proximal_section_inset_mm is -1, expected 0 to 20 mm",
        ),
        (
            "[mesh]\ngrid_mm = 0.05",
            "[mesh] grid_mm is 0.05, expected 0 (the mask's voxel grid) or 0.1 to 5 mm",
        ),
        ("[cut]\nsnap_mm = -1.0", "[cut] snap_mm is -1"),
        ("[cut]\nsliver_fraction = 2.0", "[cut] sliver_fraction is 2"),
        (
            "[cut]\ncenter_offset_mm = inf",
            "[cut] center_offset_mm is inf",
        ),
        (
            "[simulate]\nflexion_max_deg = 12.5\noutput_step_deg = 2.0",
            "[simulate] flexion_max_deg is 12.5, expected a whole number of output steps \
             (output_step_deg = 2): 12 or 14",
        ),
        (
            "[model.loads]\ncompression_n = -10.0",
            "[model] loads.compression_n is -10, expected 0 to 5000 N",
        ),
        (
            "[simulate]\nassessment_force_limit_n = 0.0",
            "[simulate] assessment_force_limit_n is 0",
        ),
        (
            "[simulate.statics]\nmax_iterations = 0",
            "[simulate.statics] max_iterations is 0, expected at least 1",
        ),
        (
            "[simulate.statics]\nmu_start = -1.0",
            "[simulate.statics] mu_start is -1",
        ),
        (
            "[simulate.statics]\nmu_max = 0.001",
            "[simulate.statics] mu_max is 0.001, expected a finite stiffness ≥ mu_start",
        ),
        (
            "[simulate.statics]\nnoise_floor_factor = 0.5",
            "[simulate.statics] noise_floor_factor is 0.5",
        ),
        (
            "[simulate.statics]\nforce_tolerance_n = inf",
            "[simulate.statics] force_tolerance_n is inf",
        ),
        (
            "[simulate.statics]\nbracket_step_mm = nan",
            "[simulate.statics] bracket_step_mm is NaN",
        ),
        (
            "[simulate.calibration]\nmax_iterations = 0",
            "[simulate.calibration] max_iterations is 0",
        ),
        (
            "[simulate.calibration]\ntolerance_n = 0.0",
            "[simulate.calibration] tolerance_n is 0",
        ),
    ];
    for (table, needle) in cases {
        let p = pipeline(&dir, "good.nii.gz", "femur = 1");
        let mut text = std::fs::read_to_string(&p).unwrap();
        text.push_str(table);
        text.push('\n');
        std::fs::write(&p, text).unwrap();
        let out = dir.join("out");
        let (code, _, stderr) = segment_to_mesh(&p, &out);
        assert_eq!(code, 2, "{table}: {stderr}");
        assert!(
            stderr.contains("pipeline.toml") && stderr.contains(needle),
            "{table}: {stderr:?} should name {needle:?}"
        );
        assert!(!out.exists(), "{table}: wrote {}", out.display());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A phantom turned by NaN degrees is refused, not written with NaN landmarks (nor a panic in
/// the NIfTI writer).
#[test]
fn a_phantom_needs_finite_angles() {
    let dir = common::temp_dir("cli-phantom-angles");
    for flag in ["--oblique-deg=nan", "--pose-deg=inf"] {
        let out = dir.join("phantom");
        let (code, _, stderr) =
            common::kneeprep(&["phantom", "--out", out.to_str().unwrap(), flag]);
        assert_eq!(code, 2, "{flag}: {stderr}");
        let name = flag.split('=').next().unwrap();
        assert!(
            stderr.contains(name) && stderr.contains("expected a finite angle"),
            "{flag}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(!out.exists(), "{flag}");
    }
    let mut nan = good_labels();
    nan.scanner_from_voxel[(0, 0)] = f64::NAN;
    let path = dir.join("nan.nii.gz");
    let err = kneeprep::io::nifti::write_label_volume(&path, &nan).unwrap_err();
    assert!(err.to_string().contains("not finite"), "{err}");
    assert!(!path.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// An output directory that cannot be made where `--out` asks for it is bad input (exit 2),
/// named: under a regular file, or in a directory the kernel's, not the user's.
#[test]
fn an_out_that_cannot_be_made_is_bad_input() {
    let dir = common::temp_dir("cli-out-unmakeable");
    let file = dir.join("a_file");
    std::fs::write(&file, "not a directory").unwrap();
    for out in [
        file.join("phantom"),
        PathBuf::from("/proc/kneeprep-phantom"),
    ] {
        let (code, _, stderr) = common::kneeprep(&["phantom", "--out", out.to_str().unwrap()]);
        assert_eq!(code, 2, "{}: {stderr}", out.display());
        assert!(
            stderr.contains("cannot write") && stderr.contains(out.to_str().unwrap()),
            "{stderr}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `kneeprep coords` of the phantom `specimen` with each (landmarks.csv, pipeline.toml) text
/// of `inputs`, each in a directory of its own under `dir` beside copies of the specimen's
/// label map and insertions, two at a time (a coords run of the phantom keeps about one core
/// busy: 10 s of wall time for 11 s of CPU): per input, in order, the exit code, stderr and
/// the run directory.
fn coords_of_each(
    specimen: &Path,
    dir: &Path,
    inputs: &[(String, String)],
) -> Vec<(i32, String, PathBuf)> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let run = |k: usize| {
        let case = dir.join(format!("case{k}"));
        std::fs::create_dir_all(&case).unwrap();
        for file in ["labels.nii.gz", "insertions.csv"] {
            std::fs::copy(specimen.join(file), case.join(file)).unwrap();
        }
        let (landmarks, pipeline) = &inputs[k];
        std::fs::write(case.join("landmarks.csv"), landmarks).unwrap();
        std::fs::write(case.join("pipeline.toml"), pipeline).unwrap();
        let out = case.join("out");
        let (code, _, stderr) = common::kneeprep(&[
            "coords",
            case.join("pipeline.toml").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]);
        (k, (code, stderr, out))
    };
    let mut done: Vec<(usize, (i32, String, PathBuf))> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..2)
            .map(|_| {
                scope.spawn(|| {
                    std::iter::from_fn(|| {
                        let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        (k < inputs.len()).then(|| run(k))
                    })
                    .collect::<Vec<_>>()
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap())
            .collect()
    });
    done.sort_by_key(|(k, _)| *k);
    done.into_iter().map(|(_, run)| run).collect()
}

/// The default phantom specimen, written into `dir/specimen`.
fn phantom_specimen(dir: &Path) -> PathBuf {
    let specimen = dir.join("specimen");
    let (code, _, stderr) =
        common::kneeprep(&["phantom", "--out", specimen.to_str().unwrap(), "--quiet"]);
    assert_eq!(code, 0, "{stderr}");
    specimen
}

/// Landmarks in metres, or a thousand times too far out, stop coords with the landmark named,
/// instead of a transepicondylar axis 0.09 mm or 87 m long; insertions off their bones stop
/// the model with the insertions file named.
#[test]
fn points_off_their_bones_are_refused() {
    let dir = common::temp_dir("cli-point-units");
    let specimen = phantom_specimen(&dir);
    // Scale the CSV's coordinates (its last three fields); give back the original text.
    let scale_csv = |path: &Path, scale: f64| {
        let good = std::fs::read_to_string(path).unwrap();
        let scaled: String = good
            .lines()
            .enumerate()
            .map(|(i, line)| {
                if i == 0 {
                    return format!("{line}\n");
                }
                let fields: Vec<&str> = line.split(',').collect();
                let (names, xyz) = fields.split_at(fields.len() - 3);
                let xyz: Vec<String> = xyz
                    .iter()
                    .map(|v| (v.parse::<f64>().unwrap() * scale).to_string())
                    .collect();
                format!("{},{}\n", names.join(","), xyz.join(","))
            })
            .collect();
        std::fs::write(path, scaled).unwrap();
        good
    };
    let out = dir.join("out");
    let run = |command: &str| {
        common::kneeprep(&[
            command,
            specimen.join("pipeline.toml").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
    };
    let landmarks = specimen.join("landmarks.csv");
    for (scale, distance) in [(1e-3, "10.9 mm"), (1e3, "mm from the femur surface")] {
        let good = scale_csv(&landmarks, scale);
        let (code, _, stderr) = run("coords");
        assert_eq!(code, 2, "×{scale}: {stderr}");
        for needle in [
            "landmarks.csv",
            "landmark lateral_epicondyle lies",
            distance,
            "max_landmark_distance_mm",
        ] {
            assert!(
                stderr.contains(needle),
                "×{scale}: {stderr:?} lacks {needle:?}"
            );
        }
        assert!(!out.join("frames.json").exists());
        std::fs::write(&landmarks, good).unwrap();
    }
    scale_csv(&specimen.join("insertions.csv"), 1e3);
    let (code, _, stderr) = run("all");
    assert_eq!(code, 2, "{stderr}");
    for needle in [
        "insertions.csv",
        "insertion lies",
        "max_insertion_distance_mm",
    ] {
        assert!(stderr.contains(needle), "{stderr:?} lacks {needle:?}");
    }
    assert!(!out.join("model.json").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A landmark whose name is a slip for one the frames read (`lateral_epicondlye`) stops the
/// run before any mesh is made, naming the file and the name meant: passed over, the one
/// meant would be found on the femur instead of given, and FemCS would move without a word.
#[test]
fn a_misspelt_landmark_is_refused_naming_the_one_meant() {
    let dir = common::temp_dir("cli-landmark-slip");
    let specimen = phantom_specimen(&dir);
    let landmarks = specimen.join("landmarks.csv");
    let good = std::fs::read_to_string(&landmarks).unwrap();
    for (slip, meant) in [
        ("lateral_epicondlye", "lateral_epicondyle"),
        ("Medial-Sulcus", "medial_sulcus"),
    ] {
        std::fs::write(&landmarks, good.replace(meant, slip)).unwrap();
        let out = dir.join("out");
        let (code, stderr) = common::quiet_coords(&specimen.join("pipeline.toml"), &out);
        assert_eq!(code, 2, "{slip}: {stderr}");
        for needle in [
            "landmarks.csv",
            &format!("landmark {slip:?} is not one the frames read, expected {meant:?}"),
        ] {
            assert!(stderr.contains(needle), "{stderr:?} lacks {needle:?}");
        }
        assert!(!out.join("meshes").exists(), "{slip}: meshes were made");
    }
    // Both spellings: the file gives the landmark twice under two names.
    std::fs::write(
        &landmarks,
        format!("{good}lat_epicondyle,48.0,-11.0,22.5\n"),
    )
    .unwrap();
    let (code, stderr) = common::quiet_coords(&specimen.join("pipeline.toml"), &dir.join("out"));
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains(
            "landmark \"lat_epicondyle\" looks like \"lateral_epicondyle\", which the file gives \
             too: expected one of the two"
        ),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// An insertions file with the LCL's femoral point and one of the sMCL's swapped passes the
/// surface check (both lie on the femur) but stops coords, naming each fibre on the wrong
/// side, before frames.json is written.
#[test]
fn collateral_insertions_swapped_are_refused() {
    let dir = common::temp_dir("cli-insertion-sides");
    let specimen = phantom_specimen(&dir);
    let path = specimen.join("insertions.csv");
    let mut lines: Vec<Vec<String>> = std::fs::read_to_string(&path)
        .unwrap()
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    let row = |lines: &[Vec<String>], fibre: &str| {
        lines
            .iter()
            .position(|l| l[0] == fibre && l[1] == "femur")
            .unwrap()
    };
    let (lcl, smcl) = (row(&lines, "LCL"), row(&lines, "sMCL_Prox_C"));
    let lcl_point: Vec<String> = lines[lcl].drain(2..5).collect();
    let smcl_point: Vec<String> = lines[smcl].drain(2..5).collect();
    lines[lcl].splice(2..2, smcl_point);
    lines[smcl].splice(2..2, lcl_point);
    let text: String = lines.iter().map(|l| l.join(",") + "\n").collect();
    std::fs::write(&path, text).unwrap();
    let out = dir.join("out");
    let (code, stderr) = common::quiet_coords(&specimen.join("pipeline.toml"), &out);
    assert_eq!(code, 2, "{stderr}");
    for needle in [
        "insertions.csv: ",
        "sMCL_Prox_C's femoral insertion lies",
        "mm lateral of the transepicondylar axis's midpoint",
        "LCL's femoral insertion lies",
        "expected lateral: are medial and lateral structures' rows swapped",
    ] {
        assert!(stderr.contains(needle), "{stderr:?} lacks {needle:?}");
    }
    assert!(!out.join("frames.json").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `[cut]` options that put a cut outside its tissue are refused naming the pipeline file
/// and the key: a split of the femoral cartilage beside it (it failed later, in the model,
/// asking for a lateral cartilage in `[input]`), and a wedge axis off the meniscus's ring
/// (offset 50 mm: five sectors over 46°, simulated until the sweep stopped at 21°).
#[test]
fn cuts_outside_their_tissue_are_refused() {
    let dir = common::temp_dir("cli-cuts");
    let specimen = phantom_specimen(&dir);
    let pipeline = specimen.join("pipeline.toml");
    let good = std::fs::read_to_string(&pipeline).unwrap();
    for (table, needles) in [
        (
            "[cut]\ncartilage_split_y_mm = 100.0",
            [
                "pipeline.toml: [cut] cartilage_split_y_mm is 100, outside the femoral_cartilage (FemCS Y ",
                "expected a plane through it",
            ],
        ),
        (
            "[cut]\ncenter_offset_mm = 50.0",
            [
                "pipeline.toml: the wedges' axis sees the ",
                "expected at least 180°: the axis, [cut] center_offset_mm = 50 from its centroid",
            ],
        ),
    ] {
        std::fs::write(&pipeline, format!("{good}{table}\n")).unwrap();
        let (code, stderr) = common::quiet_coords(&pipeline, &dir.join("out"));
        assert_eq!(code, 2, "{table}: {stderr}");
        for needle in needles {
            assert!(stderr.contains(needle), "{table}: {stderr:?} lacks {needle:?}");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Landmarks that make a valid frame the wrong way round stop coords with what the label map
/// says instead: medial and lateral swapped (FemCS Y points medially, the knee would flex
/// backwards), both on one epicondyle (Y in no particular direction), the knee declared of
/// the other side (Z's posterior is anterior), or the two menisci's labels swapped; and
/// labels that put a cartilage on another bone, femur and tibia's or two cartilages' swapped,
/// or a bone's and its cartilage's;
/// and, with found landmarks and no fibula, the menisci's labels swapped.
#[test]
fn landmarks_labels_or_a_side_the_anatomy_contradicts_are_refused() {
    let dir = common::temp_dir("cli-anatomy");
    let specimen = phantom_specimen(&dir);
    let good_landmarks = std::fs::read_to_string(specimen.join("landmarks.csv")).unwrap();
    let good_pipeline = std::fs::read_to_string(specimen.join("pipeline.toml")).unwrap();
    let coordinates = |name: &str| {
        let line = good_landmarks
            .lines()
            .find(|l| l.starts_with(&format!("{name},")))
            .unwrap();
        line.split_once(',').unwrap().1.to_string()
    };
    // The landmarks file with each (name, from) pair's name moved to from's coordinates.
    let moved = |pairs: &[(&str, &str)]| -> String {
        good_landmarks
            .lines()
            .map(|line| {
                let name = line.split(',').next().unwrap();
                match pairs.iter().find(|(n, _)| *n == name) {
                    Some((_, from)) => format!("{name},{}\n", coordinates(from)),
                    None => format!("{line}\n"),
                }
            })
            .collect()
    };
    // The pipeline with each (tissue, label, new label) relabelled.
    let relabelled = |changes: &[(&str, &str, &str)]| -> String {
        changes
            .iter()
            .fold(good_pipeline.clone(), |text, (tissue, from, to)| {
                text.replace(
                    &format!("{tissue} = {from}\n"),
                    &format!("{tissue} = {to}\n"),
                )
            })
    };
    let cases: [(String, String, &[&str]); 10] = [
        (
            moved(&[
                ("medial_sulcus", "lateral_epicondyle"),
                ("lateral_epicondyle", "medial_sulcus"),
            ]),
            good_pipeline.clone(),
            &[
                "landmarks.csv",
                "points medially",
                "lateral_meniscus lies",
                "mm medial of medial_meniscus",
                "fibula lies",
                "landmarks swapped?",
            ],
        ),
        (
            moved(&[("lateral_epicondyle", "medial_epicondyle")]),
            good_pipeline.clone(),
            &[
                "landmarks.csv",
                "mm apart, where the femur is",
                "at least half",
            ],
        ),
        (
            good_landmarks.clone(),
            good_pipeline.replace("side = \"right\"", "side = \"left\""),
            &[
                "pipeline.toml",
                "[specimen] side = \"left\"",
                "posterior of the TEA midpoint",
                "is this a right knee?",
            ],
        ),
        (
            good_landmarks.clone(),
            good_pipeline
                .replace("medial_meniscus = 10", "medial_meniscus = 9")
                .replace("lateral_meniscus = 9", "lateral_meniscus = 10"),
            &[
                "pipeline.toml",
                "fibula lies",
                "mm lateral of tibia as expected",
                "are medial_meniscus and lateral_meniscus swapped in [input]?",
            ],
        ),
        (
            good_landmarks.clone(),
            good_pipeline
                .replace("femur = 5", "femur = 6")
                .replace("tibia = 6", "tibia = 5"),
            &[
                "pipeline.toml",
                "femoral_cartilage lies nearer the tibia",
                "fibula lies nearer the femur",
                "are femur and tibia swapped in [input]?",
            ],
        ),
        (
            good_landmarks.clone(),
            good_pipeline
                .replace("femoral_cartilage = 1", "femoral_cartilage = 4")
                .replace("patellar_cartilage = 4", "patellar_cartilage = 1"),
            &[
                "pipeline.toml",
                "patellar_cartilage lies nearer the femur",
                "are femur and patella, or femoral_cartilage and patellar_cartilage, swapped",
            ],
        ),
        (
            good_landmarks.clone(),
            good_pipeline
                .replace("femur = 5", "femur = 1")
                .replace("femoral_cartilage = 1", "femoral_cartilage = 5"),
            &[
                "pipeline.toml",
                "femoral_cartilage encloses",
                "are femur and femoral_cartilage swapped in [input]?",
            ],
        ),
        // All four lie on the tibia: their shapes tell them apart.
        (
            good_landmarks.clone(),
            relabelled(&[
                ("medial_meniscus", "10", "2"),
                ("medial_tibial_cartilage", "2", "10"),
            ]),
            &[
                "pipeline.toml",
                "medial_meniscus lies nearer the tibia",
                "is less hollow",
                "are medial_tibial_cartilage and medial_meniscus swapped in [input]?",
            ],
        ),
        // Both menisci's labels the plates': the two swaps together, one way round or the
        // other (the shapes cannot tell the sides).
        (
            good_landmarks.clone(),
            relabelled(&[
                ("medial_meniscus", "10", "2"),
                ("medial_tibial_cartilage", "2", "10"),
                ("lateral_meniscus", "9", "3"),
                ("lateral_tibial_cartilage", "3", "9"),
            ]),
            &[
                "pipeline.toml",
                "lateral_meniscus lies nearer the tibia",
                "are medial_tibial_cartilage and medial_meniscus, and lateral_tibial_cartilage \
                 and lateral_meniscus, or",
            ],
        ),
        // Without the fibula, the menisci and the tibial cartilages tie over which end is
        // lateral; the scanner's convention breaks it, and the menisci are named.
        (
            good_landmarks.clone(),
            good_pipeline
                .replace("landmarks = \"landmarks.csv\"", "landmarks = \"auto\"")
                .replace("fibula = 8\n", "")
                .replace("medial_meniscus = 10", "medial_meniscus = 9")
                .replace("lateral_meniscus = 9", "lateral_meniscus = 10"),
            &[
                "pipeline.toml",
                "lateral_tibial_cartilage lies",
                "are medial_meniscus and lateral_meniscus swapped in [input]?",
            ],
        ),
    ];
    // The lateral meniscus's and cartilage's labels swapped: the medial meniscus, rightly
    // labelled, is nearer the tibia and less hollow than the ring under the lateral plate's
    // label (on the demo phantom 1.83 mm and 0.54 against 1.93 mm and 0.71), which the swap
    // explains; the error leaves it out.
    let lateral_swap = relabelled(&[
        ("lateral_meniscus", "9", "3"),
        ("lateral_tibial_cartilage", "3", "9"),
    ]);
    let mut inputs = vec![(good_landmarks.clone(), good_pipeline.clone())];
    inputs.extend(cases.iter().map(|(l, p, _)| (l.clone(), p.clone())));
    inputs.push((good_landmarks.clone(), lateral_swap));
    let mut runs = coords_of_each(&specimen, &dir, &inputs).into_iter();
    let (code, stderr, out) = runs.next().unwrap();
    assert_eq!(code, 0, "{stderr}");
    let frames: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("frames.json")).unwrap()).unwrap();
    let anatomy = &frames["anatomy"];
    let offsets = anatomy["lateral_offsets"].as_object().unwrap();
    assert_eq!(offsets.len(), 3, "{offsets:?}");
    for offset in offsets
        .values()
        .chain([&anatomy["patella_anterior_of_tea_midpoint_mm"]])
    {
        assert!(offset.as_f64().unwrap() > 20.0, "{anatomy}");
    }
    let placement = frames["placement"].as_object().unwrap();
    assert_eq!(placement.len(), 5, "{placement:?}");
    let shapes = frames["meniscus_shapes"].as_object().unwrap();
    assert_eq!(shapes.len(), 4, "{shapes:?}");
    for ((_, _, needles), (code, stderr, out)) in cases.iter().zip(runs.by_ref()) {
        assert_eq!(code, 2, "{stderr}");
        for needle in needles.iter() {
            assert!(stderr.contains(needle), "{stderr:?} lacks {needle:?}");
        }
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(!out.join("frames.json").exists());
    }
    let (code, stderr, _) = runs.next().unwrap();
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("[input]: lateral_meniscus lies nearer the tibia")
            && stderr
                .contains("are lateral_tibial_cartilage and lateral_meniscus swapped in [input]?")
            && !stderr.contains("medial_meniscus lies"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every file under `dir` whose name marks an unfinished atomic write.
fn temp_files(dir: &Path) -> Vec<PathBuf> {
    let mut found = vec![];
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else if kneeprep::io::atomic::temp_target(&entry.file_name().to_string_lossy())
                .is_some()
            {
                found.push(path);
            }
        }
    }
    found
}

/// Ctrl-C in the middle of a write: the unfinished file is removed, the finished ones stay,
/// and the exit code says the run was interrupted (130).
#[test]
fn an_interrupted_run_leaves_no_unfinished_file() {
    let dir = common::temp_dir("cli-interrupt");
    let specimen = phantom_specimen(&dir);
    let out = dir.join("out");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_kneeprep"))
        .args(["--quiet", "all"])
        .arg(specimen.join("pipeline.toml"))
        .arg("--out")
        .arg(&out)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Interrupt as soon as a write is seen under way (the meshes' ASCII STLs take a while).
    let seen = loop {
        if !temp_files(&out).is_empty() {
            break true;
        }
        if child.try_wait().unwrap().is_some() {
            break false;
        }
        std::thread::sleep(std::time::Duration::from_micros(200));
    };
    assert!(seen, "the run ended before any write was seen under way");
    let status = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("interrupted"), "{stderr}");
    assert_eq!(temp_files(&out), Vec::<PathBuf>::new());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn good_input_writes_everything_atomically_and_quiet_is_quiet() {
    let dir = common::temp_dir("cli-good");
    kneeprep::io::nifti::write_label_volume(&dir.join("good.nii.gz"), &good_labels()).unwrap();
    let p = pipeline(&dir, "good.nii.gz", "femur = 1");
    let out = dir.join("out");
    let (code, stdout, stderr) = common::kneeprep(&[
        "--quiet",
        "segment-to-mesh",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stderr.is_empty() && stdout.is_empty(),
        "--quiet must print nothing: {stderr}"
    );
    for f in [
        "meshes/raw/femur.stl",
        "meshes/femur.stl",
        "mesh_report.json",
        "resolved.toml",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let stl = std::fs::read_to_string(out.join("meshes/femur.stl")).unwrap();
    assert!(stl.starts_with("solid femur"), "ASCII STL by default");
    let leftovers: Vec<_> = common::files_under(&out)
        .into_iter()
        .filter(|p| p.contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("mesh_report.json")).unwrap())
            .unwrap();
    // The input as read: its size and the SHA-256 of its bytes (io::digest checks the
    // digest itself on the standard's examples).
    let labels = std::fs::read(dir.join("good.nii.gz")).unwrap();
    let input = &report["inputs"][0];
    assert_eq!(input["role"], "labels");
    assert_eq!(input["bytes"], labels.len());
    assert_eq!(
        input["sha256"].as_str().unwrap(),
        kneeprep::io::digest::sha256(&labels[..]).unwrap().1
    );
    assert_eq!(report["inputs"].as_array().unwrap().len(), 1);
    let femur = &report["tissues"]["femur"];
    assert_eq!(femur["label"], 1);
    assert_eq!(femur["voxels"], 216);
    assert_eq!(femur["watertight"], true);
    // 6³ voxels of 0.5 mm = 27 mm³. The anti-aliasing blur rounds the 12 edges of so small a
    // cube (3 mm) off by a few per cent (measured 25.05 mm³); it never adds volume.
    let v = femur["volume_mm3"].as_f64().unwrap();
    assert!(v > 24.5 && v < 27.0, "volume {v}");
    // resolved.toml is a pipeline file that runs again.
    let (code, _, stderr) = common::kneeprep(&[
        "--quiet",
        "segment-to-mesh",
        out.join("resolved.toml").to_str().unwrap(),
        "--out",
        dir.join("again").to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(
        std::fs::read(out.join("meshes/femur.stl")).unwrap(),
        std::fs::read(dir.join("again/meshes/femur.stl")).unwrap()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `kneeprep simulate` on a directory without a model, on a model whose part mesh is missing,
/// and with another pipeline file but no output directory of its own: exit 2, the file named.
#[test]
fn simulate_needs_a_model_and_an_out_of_its_own_for_other_options() {
    let dir = common::temp_dir("cli-simulate");
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    let run_arg = run.to_str().unwrap();
    let (code, _, stderr) = common::kneeprep(&["simulate", run_arg]);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("model.json")
            && stderr.contains("cannot read")
            && stderr.contains("expected a run directory that `kneeprep all` wrote its model into"),
        "{stderr}"
    );

    std::fs::write(run.join("model.json"), "{\"bodies\": 3}").unwrap();
    let (code, _, stderr) = common::kneeprep(&["simulate", run_arg]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("not a kneeprep model"), "{stderr}");

    let other = dir.join("other.toml");
    std::fs::write(&other, "").unwrap();
    let (code, _, stderr) =
        common::kneeprep(&["simulate", run_arg, "--pipeline", other.to_str().unwrap()]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("--out"), "{stderr}");
    let (code, _, stderr) = common::kneeprep(&[
        "simulate",
        run_arg,
        "--pipeline",
        other.to_str().unwrap(),
        "--out",
        run_arg,
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("expected another one"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// `--threads 1` and `--threads 2` write the same bytes: every file of an `all` run on a
/// coarse phantom, but for the timings (`mesh_report.json`'s `timings_s`, `timings.json`'s seconds, `report.html`).
/// `--threads 0` is refused, and `--verbose` says how many there are.
#[test]
fn the_thread_count_changes_no_output() {
    let dir = common::temp_dir("cli-threads");
    let specimen = dir.join("specimen");
    let (code, _, stderr) = common::kneeprep(&[
        "--quiet",
        "phantom",
        "--out",
        specimen.to_str().unwrap(),
        "--spacing-mm",
        "1.0",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let pipeline = specimen.join("pipeline.toml");
    let with_threads = |threads: &str, args: &[&str]| {
        let (code, _, stderr) = common::kneeprep(&[&["--threads", threads], args].concat());
        (code, stderr)
    };
    let run_with = |threads: &str| {
        let out = dir.join(format!("threads-{threads}"));
        let (code, stderr) = with_threads(
            threads,
            &[
                "--quiet",
                "all",
                pipeline.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
        );
        (code, stderr, out)
    };
    let (code, stderr, _) = run_with("0");
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("--threads"), "{stderr}");
    // Far more threads than cores would only thrash (65535 hung): refused, with the bound.
    let (code, stderr, out) = run_with("60000");
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("--threads: 60000 threads, expected 1 to") && stderr.contains("per core"),
        "{stderr}"
    );
    assert!(!out.exists());
    let from_rayon = std::process::Command::new(env!("CARGO_BIN_EXE_kneeprep"))
        .args([
            "nifti-info",
            specimen.join("labels.nii.gz").to_str().unwrap(),
        ])
        .env("RAYON_NUM_THREADS", "60000")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&from_rayon.stderr);
    assert_eq!(from_rayon.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("RAYON_NUM_THREADS: 60000 threads, expected 1 to"),
        "{stderr}"
    );
    let labels = specimen.join("labels.nii.gz");
    for threads in ["1", "3"] {
        let (code, stderr) = with_threads(
            threads,
            &["--verbose", "nifti-info", labels.to_str().unwrap()],
        );
        assert_eq!(code, 0, "{stderr}");
        assert!(
            stderr.contains(&format!("worker threads: {threads}\n")),
            "{stderr}"
        );
    }
    let (code, stderr, one) = run_with("1");
    assert_eq!(code, 0, "{stderr}");
    let (code, stderr, two) = run_with("2");
    assert_eq!(code, 0, "{stderr}");
    let files = common::files_under(&one);
    assert_eq!(files.len(), common::files_under(&two).len());
    assert!(files.len() > 30, "{} files", files.len());
    for relative in files {
        let (a, b) = (
            std::fs::read(one.join(&relative)).unwrap(),
            std::fs::read(two.join(&relative)).unwrap(),
        );
        match relative.as_str() {
            "report.html" => {}
            "mesh_report.json" => {
                let untimed = |bytes: &[u8]| {
                    let mut v: serde_json::Value = serde_json::from_slice(bytes).unwrap();
                    v.as_object_mut().unwrap().remove("timings_s").unwrap();
                    v
                };
                assert_eq!(untimed(&a), untimed(&b), "mesh_report.json");
            }
            // The same stages, in the same order; only the seconds differ.
            "timings.json" => {
                assert_eq!(common::timed_stages(&a), common::timed_stages(&b));
            }
            name => assert!(a == b, "{name} differs between 1 and 2 threads"),
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
