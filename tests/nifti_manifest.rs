//! Needs ../shared/data: every NIfTI file written by other tools reads as its manifest (raw
//! header fields, nibabel's affine and data statistics) says. NIfTI-2 is refused clearly.

mod common;

use kneeprep::io::nifti;
use serde_json::Value;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a.is_nan() && b.is_nan()) || (a - b).abs() <= rel * (1.0 + b.abs())
}

#[test]
fn every_manifest_file_reads_as_documented() {
    let Some(shared) = common::shared_data() else {
        return;
    };
    let dir = shared.join("nifti");
    // Python's json writes NaN as a bare token, which JSON does not have: read it as null.
    let text = std::fs::read_to_string(dir.join("manifest.json"))
        .unwrap()
        .replace("NaN", "null");
    let manifest: Vec<Value> = serde_json::from_str(&text).unwrap();
    assert!(manifest.len() >= 9);
    for entry in &manifest {
        let path = dir.join(entry["path"].as_str().unwrap());
        let raw = &entry["header_raw"];
        let magic = raw["magic"].as_str().unwrap();
        if magic.starts_with("n+2") || magic.starts_with("ni2") {
            let err = nifti::read_header(&path).unwrap_err().to_string();
            assert!(
                err.contains("NIfTI-2") && err.contains("not supported"),
                "{err}"
            );
            continue;
        }
        let header = nifti::read_header(&path).unwrap_or_else(|e| panic!("{e}"));
        let dims: Vec<u16> = raw["dim"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u16)
            .collect();
        assert_eq!(header.dim.to_vec(), dims, "{}", path.display());
        assert_eq!(
            i64::from(header.datatype),
            raw["datatype"].as_i64().unwrap()
        );
        let big = entry["endian"].as_str() == Some("big");
        assert_eq!(
            header.endianness == ::nifti::Endianness::Big,
            big,
            "{}",
            path.display()
        );

        let (affine, _, _) = nifti::scanner_from_voxel(&path, &header).unwrap();
        let expected = entry["nibabel"]["affine"].as_array().unwrap();
        for r in 0..4 {
            for c in 0..4 {
                let e = f(&expected[r][c]);
                assert!(
                    (affine[(r, c)] - e).abs() < 1e-4,
                    "{} affine[{r}][{c}] = {} expected {e}",
                    path.display(),
                    affine[(r, c)]
                );
            }
        }

        let Some(stats) = entry.get("data").filter(|d| d.is_object()) else {
            continue;
        };
        let data = nifti::read_nifti_data(&path).unwrap_or_else(|e| panic!("{e}"));
        let shape: Vec<usize> = entry["nibabel"]["shape"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(data.shape, shape, "{}", path.display());
        let (slope, inter) = (f64::from(header.scl_slope), f64::from(header.scl_inter));
        let to_raw = |v: f64| if slope != 0.0 { (v - inter) / slope } else { v };
        let finite: Vec<f64> = data
            .values
            .iter()
            .copied()
            .filter(|v| !v.is_nan())
            .collect();
        let min = finite.iter().copied().fold(f64::INFINITY, f64::min);
        let max = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert!(
            close(min, f(&stats["scaled_min"]), 1e-6),
            "{} min {min}",
            path.display()
        );
        assert!(
            close(max, f(&stats["scaled_max"]), 1e-6),
            "{} max {max}",
            path.display()
        );
        let nans = data.values.len() - finite.len();
        assert_eq!(
            nans as i64,
            stats["scaled_nan_count"].as_i64().unwrap(),
            "{}",
            path.display()
        );
        let raw_sum: f64 = data.values.iter().map(|&v| to_raw(v)).sum();
        assert!(
            close(raw_sum, f(&stats["raw_sum"]), 1e-6),
            "{} raw sum {raw_sum}",
            path.display()
        );
        assert!(
            close(to_raw(data.values[0]), f(&stats["value_at_0"]), 1e-6),
            "{} value at 0",
            path.display()
        );
        let centre: Vec<usize> = stats["center_index"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect();
        let mut index = 0;
        for a in (0..centre.len()).rev() {
            index = index * data.shape[a] + centre[a];
        }
        assert!(
            close(
                data.values[index],
                f(&stats["scaled_value_at_center"]),
                1e-6
            ),
            "{} centre",
            path.display()
        );
        assert!(
            close(
                to_raw(data.values[index]),
                f(&stats["raw_value_at_center"]),
                1e-5
            ),
            "{} raw centre",
            path.display()
        );

        // The 3-D reader takes exactly the single-volume files.
        let single = data.shape.iter().skip(3).product::<usize>() == 1;
        match nifti::read_nifti(&path) {
            Ok(v) => assert!(single && v.volume.data.len() == data.values.len()),
            Err(e) => assert!(
                !single && e.to_string().contains("expected one 3-D volume"),
                "{e}"
            ),
        }
    }
}
