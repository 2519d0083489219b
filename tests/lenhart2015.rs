//! Needs ../shared/data: the real lenhart2015 knee. Bone surfaces from the label map must lie on
//! the source meshes they were voxelised from; both label maps (0.4 and 0.8 mm) run end to end.

mod common;

use std::path::Path;

use kneeprep::config::Pipeline;
use kneeprep::mesh::distance::DistanceField;
use kneeprep::mesh::{topology, TriMesh};
use kneeprep::pipeline::segment_to_mesh;
use kneeprep::progress::Ui;
use kneeprep::tissue::Tissue;
use nalgebra::Matrix4;

fn pipeline(name: &str) -> Pipeline {
    Pipeline::load(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("pipelines")
            .join(name),
    )
    .unwrap()
}

/// The source mesh of a bone, in the label map's mm frame (labels.json `mesh_to_world_mm`).
fn source_mesh(knee: &Path, file: &str) -> TriMesh {
    let labels: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(knee.join("labels.json")).unwrap()).unwrap();
    let rows = &labels["mesh_to_world_mm"][file];
    let m = Matrix4::from_fn(|r, c| rows[r][c].as_f64().unwrap());
    let mut mesh = kneeprep::io::stl::read(&knee.join("meshes").join(file)).unwrap();
    mesh.map_vertices(|p| m.transform_point(p));
    mesh
}

fn percentile(values: &mut [f64], q: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    values[((values.len() - 1) as f64 * q).round() as usize]
}

/// `volume_change_max` (%) bounds the surface volume against the voxel count: the isosurface
/// rounds the rims of sheets that are only about two voxels thick (the tibial cartilage at
/// 0.8 mm: measured −9.7 %; at 0.4 mm every tissue is within −3 %).
fn check_bones(name: &str, mean_max: f64, p99_max: f64, volume_change_max: f64) {
    let Some(shared) = common::shared_data() else {
        return;
    };
    let knee = shared.join("knees/lenhart2015");
    let pipeline = pipeline(name);
    let out = common::temp_dir(name);
    let stage = segment_to_mesh::run(
        &pipeline,
        &kneeprep::io::digest::ReadFiles::read(&pipeline.input_files()),
        &out,
        &Ui {
            quiet: true,
            verbose: false,
        },
    )
    .unwrap();
    assert_eq!(stage.surfaces.len(), 10);
    for s in &stage.surfaces {
        let check = topology::check(&s.mesh);
        assert!(
            check.is_closed_manifold() && check.components == 1,
            "{}: {check:?}",
            s.tissue
        );
        assert_eq!(s.report.wrap.shared_voxels, 0, "{}", s.tissue);
        // The surface encloses the mask's volume (label volumes from labels.json).
        let change =
            (s.report.volume_mm3 - s.report.mask_volume_mm3) / s.report.mask_volume_mm3 * 100.0;
        eprintln!(
            "{name} {:<26} mask {:>9.1} mm³  surface {:+.2} %  {} triangles",
            s.tissue.name(),
            s.report.mask_volume_mm3,
            change,
            s.report.triangles
        );
        assert!(
            change.abs() < volume_change_max,
            "{}: {change:.2} %",
            s.tissue
        );
    }
    // The grid's S extent: vertices on the flat caps where the scan cuts a shaft are not on
    // the source mesh, so those within 1.5 mm of the crop planes are left out.
    let (volume, _) = kneeprep::io::nifti::read_label_volume(&knee.join(if name.contains("0p8") {
        "labels_0p8mm.nii.gz"
    } else {
        "labels.nii.gz"
    }))
    .unwrap();
    let s_lo = volume.scanner_from_voxel[(2, 3)];
    let s_hi = volume
        .to_scanner(&nalgebra::Point3::new(
            0.0,
            0.0,
            (volume.dims[2] - 1) as f64,
        ))
        .z;
    for (tissue, file) in [
        (Tissue::Femur, "lenhart2015-R-femur-bone.stl"),
        (Tissue::Tibia, "lenhart2015-R-tibia-bone.stl"),
        (Tissue::Patella, "lenhart2015-R-patella-bone.stl"),
        (Tissue::Fibula, "lenhart2015-R-fibula-bone.stl"),
    ] {
        let n = stage
            .surfaces
            .iter()
            .position(|s| s.tissue == tissue)
            .unwrap();
        let field = DistanceField::new(&source_mesh(&knee, file)).unwrap();
        for (what, mesh, mean_bound) in [
            ("raw", &stage.surfaces[n].mesh, mean_max),
            // The bound for smoothed bones: 0.3 mm mean.
            ("smoothed", &stage.smoothed[n].0, mean_max.max(0.3)),
        ] {
            let mut kept = mesh.clone();
            kept.vertices
                .retain(|p| p.z > s_lo + 1.5 && p.z < s_hi - 1.5);
            kept.triangles.clear();
            let mut d = field.distances(&kept);
            let mean = d.iter().sum::<f64>() / d.len() as f64;
            let p99 = percentile(&mut d, 0.99);
            eprintln!("{name} {tissue:<8} {what:<8} distance to source: mean {mean:.3} mm, p99 {p99:.3} mm ({} vertices)", d.len());
            assert!(
                mean < mean_bound && p99 < p99_max,
                "{tissue} {what}: mean {mean:.3}, p99 {p99:.3}"
            );
        }
    }
    // Every cartilage and meniscus passed the smoothing guard (the run would have failed
    // otherwise); the figures go to the log.
    for (s, (_, smoothing)) in stage.surfaces.iter().zip(&stage.smoothed) {
        eprintln!(
            "{name} {:<26} smoothing {:+.3} % in {} steps, self-intersections {:?}",
            s.tissue.name(),
            smoothing.volume_change_percent,
            smoothing.steps.len(),
            smoothing.self_intersections
        );
        assert!(smoothing.volume_change_percent.abs() < 4.0);
        if !s.tissue.is_bone() {
            assert_eq!(smoothing.self_intersections, Some(0), "{}", s.tissue);
        }
    }
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn bones_at_0p4mm_lie_on_their_source_meshes() {
    check_bones("lenhart2015.toml", 0.25, 1.0, 4.0);
}

/// Twice the voxel size, twice the bounds.
#[test]
fn bones_at_0p8mm_lie_on_their_source_meshes() {
    check_bones("lenhart2015_0p8mm.toml", 0.5, 2.0, 12.0);
}
