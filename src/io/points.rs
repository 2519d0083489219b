//! Landmark (`name,x_mm,y_mm,z_mm`) and ligament insertion (`fiber,body,x_mm,y_mm,z_mm[,…]`)
//! CSV files, in scanner millimetres.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Point3;

/// A points file that could not be read.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", path.display())]
pub struct PointsError {
    pub path: PathBuf,
    pub message: String,
}

/// One row of an insertions file.
#[derive(Debug, Clone, PartialEq)]
pub struct Insertion {
    pub fiber: String,
    pub body: String,
    pub point_mm: Point3<f64>,
    /// Any further columns, kept as they were.
    pub extra: Vec<String>,
}

fn fail(path: &Path, message: String) -> PointsError {
    PointsError {
        path: path.to_path_buf(),
        message,
    }
}

/// A CSV header and its records, each with its line number.
type Table = (Vec<String>, Vec<(usize, csv::StringRecord)>);

/// The error for a file that could not be read, with the I/O error's text.
pub fn unreadable(path: &Path, why: &str) -> PointsError {
    fail(path, format!("cannot read: {why}"))
}

fn read_file(path: &Path) -> Result<Vec<u8>, PointsError> {
    std::fs::read(path).map_err(|e| unreadable(path, &e.to_string()))
}

/// The table in `bytes` (the file at `path`, which names it in errors).
fn rows(path: &Path, bytes: &[u8], first: &str) -> Result<Table, PointsError> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(false)
        .from_reader(bytes);
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| fail(path, format!("cannot read the header: {e}")))?
        .iter()
        .map(str::to_string)
        .collect();
    let expected = [first, "x_mm", "y_mm", "z_mm"];
    let offset = usize::from(first == "fiber");
    let columns: Vec<&str> = header.iter().map(String::as_str).collect();
    let ok = columns.first() == Some(&first)
        && (offset == 0 || columns.get(1) == Some(&"body"))
        && columns.get(1 + offset..4 + offset) == Some(&expected[1..]);
    if !ok {
        let wanted = if offset == 1 {
            "fiber,body,x_mm,y_mm,z_mm"
        } else {
            "name,x_mm,y_mm,z_mm"
        };
        return Err(fail(
            path,
            format!(
                "header is {:?}, expected it to start with {wanted}",
                header.join(",")
            ),
        ));
    }
    let mut out = Vec::new();
    for (n, record) in reader.records().enumerate() {
        let record = record.map_err(|e| fail(path, format!("row {}: {e}", n + 2)))?;
        out.push((n + 2, record));
    }
    Ok((header, out))
}

/// The farthest a scanner coordinate may lie from the scanner's origin (mm): 100 m, past any
/// scanner's bore. A point beyond it is in other units or garbled, and squared it would
/// overflow the distances the stages measure (10²⁰⁰ mm passed as a finite number and failed
/// in a fibre's toe spline, naming no file).
const MAX_COORDINATE_MM: f64 = 1e5;

fn point(
    path: &Path,
    line: usize,
    record: &csv::StringRecord,
    start: usize,
) -> Result<Point3<f64>, PointsError> {
    let mut c = [0.0; 3];
    for (a, name) in ["x_mm", "y_mm", "z_mm"].iter().enumerate() {
        let text = record.get(start + a).unwrap_or("");
        c[a] = text
            .parse::<f64>()
            .ok()
            .filter(|v| v.abs() <= MAX_COORDINATE_MM)
            .ok_or_else(|| {
                fail(
                    path,
                    format!(
                        "row {line}: {name} is {text:?}, expected a number of millimetres \
                         within ±{MAX_COORDINATE_MM}"
                    ),
                )
            })?;
    }
    Ok(Point3::from(c))
}

/// Read a landmarks file. Names must be unique.
pub fn read_landmarks(path: &Path) -> Result<BTreeMap<String, Point3<f64>>, PointsError> {
    parse_landmarks(path, &read_file(path)?)
}

/// [`read_landmarks`] of the file's bytes (as read from `path`, which names it in errors).
pub fn parse_landmarks(
    path: &Path,
    bytes: &[u8],
) -> Result<BTreeMap<String, Point3<f64>>, PointsError> {
    let (_, records) = rows(path, bytes, "name")?;
    let mut out = BTreeMap::new();
    for (line, record) in records {
        let name = record.get(0).unwrap_or("").to_string();
        let p = point(path, line, &record, 1)?;
        if out.insert(name.clone(), p).is_some() {
            return Err(fail(
                path,
                format!("row {line}: landmark {name:?} is given twice"),
            ));
        }
    }
    Ok(out)
}

/// Read an insertions file (two rows per fibre are checked by the model stage).
pub fn read_insertions(path: &Path) -> Result<(Vec<String>, Vec<Insertion>), PointsError> {
    parse_insertions(path, &read_file(path)?)
}

/// [`read_insertions`] of the file's bytes (as read from `path`, which names it in errors).
pub fn parse_insertions(
    path: &Path,
    bytes: &[u8],
) -> Result<(Vec<String>, Vec<Insertion>), PointsError> {
    let (header, records) = rows(path, bytes, "fiber")?;
    let mut out = Vec::new();
    for (line, record) in records {
        out.push(Insertion {
            fiber: record.get(0).unwrap_or("").to_string(),
            body: record.get(1).unwrap_or("").to_string(),
            point_mm: point(path, line, &record, 2)?,
            extra: record.iter().skip(5).map(str::to_string).collect(),
        });
    }
    Ok((header, out))
}

/// Landmarks as CSV text.
pub fn landmarks_csv(landmarks: &BTreeMap<String, Point3<f64>>) -> String {
    let mut s = String::from("name,x_mm,y_mm,z_mm\n");
    for (name, p) in landmarks {
        s.push_str(&format!("{name},{:.4},{:.4},{:.4}\n", p.x, p.y, p.z));
    }
    s
}

/// Insertions as CSV text with `header`.
pub fn insertions_csv(header: &[String], insertions: &[Insertion]) -> String {
    let mut writer = csv::Writer::from_writer(Vec::new());
    let _ = writer.write_record(header);
    for i in insertions {
        let mut row = vec![
            i.fiber.clone(),
            i.body.clone(),
            format!("{:.4}", i.point_mm.x),
            format!("{:.4}", i.point_mm.y),
            format!("{:.4}", i.point_mm.z),
        ];
        row.extend(i.extra.iter().cloned());
        let _ = writer.write_record(&row);
    }
    String::from_utf8(writer.into_inner().unwrap_or_default()).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_coordinate_must_be_a_number_of_millimetres_a_scanner_could_hold() {
        let path = Path::new("landmarks.csv");
        let read =
            |row: &str| parse_landmarks(path, format!("name,x_mm,y_mm,z_mm\n{row}\n").as_bytes());
        assert_eq!(
            read("medial_sulcus,1.5,-2,1e5").unwrap()["medial_sulcus"].z,
            1e5
        );
        for (row, field, text) in [
            ("medial_sulcus,nan,0,0", "x_mm", "nan"),
            ("medial_sulcus,0,inf,0", "y_mm", "inf"),
            ("medial_sulcus,0,0,1e200", "z_mm", "1e200"),
            ("medial_sulcus,0,0,-100000.5", "z_mm", "-100000.5"),
            ("medial_sulcus,0,0,", "z_mm", ""),
        ] {
            let error = read(row).unwrap_err();
            assert_eq!(error.path, path);
            assert_eq!(
                error.message,
                format!(
                    "row 2: {field} is {text:?}, expected a number of millimetres within ±100000"
                ),
                "{row}"
            );
        }
        let insertions = "fiber,body,x_mm,y_mm,z_mm\nACL_1,femur,1e200,0,0\n";
        let error = parse_insertions(Path::new("insertions.csv"), insertions.as_bytes());
        assert!(error.unwrap_err().message.contains("x_mm is \"1e200\""));
    }
}
