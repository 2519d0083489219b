//! Tables of body poses: OpenSim STO (v3: a header closed by `endheader`, then tab-separated
//! columns) or CSV, with a `time` column and, per body, the 16 entries of its 4×4 pose row by
//! row (`<body>_T11 … <body>_T44`). The header's `nRows` is not trusted: rows are counted.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Matrix4;

/// A pose table that could not be read.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", path.display())]
pub struct PoseTableError {
    pub path: PathBuf,
    pub message: String,
}

/// One row: its time (or frame number) and each body's 4×4 pose, in the file's units.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseRow {
    pub time: f64,
    pub poses: BTreeMap<String, Matrix4<f64>>,
}

/// Read a pose table.
pub fn read(path: &Path) -> Result<Vec<PoseRow>, PoseTableError> {
    let fail = |message: String| PoseTableError {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| fail(format!("cannot read: {e}")))?;
    let mut lines = text.lines().enumerate();
    if text.lines().any(|l| l.trim() == "endheader") {
        for (_, line) in lines.by_ref() {
            if line.trim() == "endheader" {
                break;
            }
        }
    }
    let (_, header) = lines
        .find(|(_, l)| !l.trim().is_empty())
        .ok_or_else(|| fail("no column header".into()))?;
    let sep = if header.contains('\t') { '\t' } else { ',' };
    let columns: Vec<&str> = header.split(sep).map(str::trim).collect();
    if columns.first() != Some(&"time") {
        return Err(fail(format!(
            "first column is {:?}, expected \"time\"",
            columns.first().unwrap_or(&"")
        )));
    }
    let mut bodies: BTreeMap<String, [usize; 16]> = BTreeMap::new();
    for (c, name) in columns.iter().enumerate().skip(1) {
        let Some((body, entry)) = name.rsplit_once("_T") else {
            return Err(fail(format!(
                "column {name:?} is not <body>_T<row><column>"
            )));
        };
        let rc: Vec<u32> = entry.chars().filter_map(|ch| ch.to_digit(10)).collect();
        if entry.len() != 2
            || rc.len() != 2
            || !(1..=4).contains(&rc[0])
            || !(1..=4).contains(&rc[1])
        {
            return Err(fail(format!(
                "column {name:?}: expected an entry T11 … T44"
            )));
        }
        let slot = bodies.entry(body.to_string()).or_insert([usize::MAX; 16]);
        slot[((rc[0] - 1) * 4 + (rc[1] - 1)) as usize] = c;
    }
    for (body, slots) in &bodies {
        if slots.contains(&usize::MAX) {
            return Err(fail(format!(
                "body {body:?} lacks some of its 16 columns T11 … T44"
            )));
        }
    }
    let mut rows = Vec::new();
    for (n, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let values: Vec<f64> = line
            .split(sep)
            .map(|v| {
                v.trim()
                    .parse::<f64>()
                    .map_err(|_| fail(format!("line {}: {v:?} is not a number", n + 1)))
            })
            .collect::<Result<_, _>>()?;
        if values.len() != columns.len() {
            return Err(fail(format!(
                "line {}: {} values, expected {}",
                n + 1,
                values.len(),
                columns.len()
            )));
        }
        let poses = bodies
            .iter()
            .map(|(b, slots)| {
                (
                    b.clone(),
                    Matrix4::from_row_slice(&slots.map(|c| values[c])),
                )
            })
            .collect();
        rows.push(PoseRow {
            time: values[0],
            poses,
        });
    }
    if rows.is_empty() {
        return Err(fail("no data rows".into()));
    }
    Ok(rows)
}
