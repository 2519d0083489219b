//! The landmark names the frames read, and which other names in a landmarks file look like a
//! slip for one of them.
//!
//! A given landmark always wins over a found one, and a missing one is found on the femur
//! (SPEC section 0: finding is "never a silent replacement for given ones"). So a name spelt
//! `lateral_epicondlye` or `lat_epicondyle` must not pass as an extra point: the lateral
//! epicondyle would be found instead of the one given, and FemCS would move without a word.
//! Other names (a tibial spine, Gerdy's tubercle) are carried into `femcs/landmarks.csv`
//! unread.

/// The landmarks FemCS is built from or checked against, as the file names them.
pub const READ: [&str; 3] = ["lateral_epicondyle", "medial_epicondyle", "medial_sulcus"];

/// The read landmark that `name` looks like a slip for, if it is none of them itself: the same
/// words in other case or with other separators, each word shortened (`lat_epicondyle`,
/// `Medial-Epi`), or within two letters' edits of one (`lateral_epicondlye`).
pub fn slip_for(name: &str) -> Option<&'static str> {
    if READ.contains(&name) {
        return None;
    }
    let words = |s: &str| -> Vec<String> {
        s.split(|c: char| !c.is_alphanumeric())
            .filter(|w| !w.is_empty())
            .map(str::to_lowercase)
            .collect()
    };
    let given = words(name);
    READ.into_iter().find(|read| {
        let wanted = words(read);
        let shortened = given.len() == wanted.len()
            && given
                .iter()
                .zip(&wanted)
                .all(|(g, w)| g.len() >= 3 && w.starts_with(g.as_str()));
        shortened || edits(&given.join("_"), read) <= 2
    })
}

/// Levenshtein distance: the fewest single-character insertions, deletions and substitutions
/// that turn `a` into `b`.
fn edits(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diagonal = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let substituted = diagonal + usize::from(ca != *cb);
            diagonal = row[j + 1];
            row[j + 1] = substituted.min(row[j] + 1).min(row[j + 1] + 1);
        }
    }
    row[b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slips_are_told_from_other_landmarks() {
        for (slip, meant) in [
            ("lateral_epicondlye", "lateral_epicondyle"),
            ("Lateral-Epicondyle", "lateral_epicondyle"),
            ("lat_epicondyle", "lateral_epicondyle"),
            ("med_epi", "medial_epicondyle"),
            ("medial sulcus", "medial_sulcus"),
            ("medial_sulcs", "medial_sulcus"),
        ] {
            assert_eq!(slip_for(slip), Some(meant), "{slip}");
        }
        for other in [
            "lateral_epicondyle",
            "medial_tibial_spine",
            "gerdy_tubercle",
            "fibular_head_tip",
            "femoral_shaft_center_proximal",
            "me",
        ] {
            assert_eq!(slip_for(other), None, "{other}");
        }
    }

    #[test]
    fn edits_count_insertions_deletions_and_substitutions() {
        assert_eq!(edits("", "abc"), 3);
        assert_eq!(edits("kitten", "sitting"), 3);
        assert_eq!(edits("sulcus", "sulcus"), 0);
        assert_eq!(edits("epicondlye", "epicondyle"), 2);
    }
}
