//! The paper's own numbers, printed beside ours (Tables I and II).

/// One cell of the paper's tables: G-means and the number of support vectors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperCell {
    /// G-means as a fraction (0.93 for 93%).
    pub g_mean: f64,
    /// Support vectors.
    pub support_vectors: u32,
}

const fn cell(g_mean: f64, support_vectors: u32) -> PaperCell {
    PaperCell {
        g_mean,
        support_vectors,
    }
}

/// The paper's data set columns.
pub const PAPER_COLUMNS: [&str; 4] = ["DS1", "DS2", "DS3", "DS4"];

/// Table I / II, SSL with basic auto labeling (no feature biasing).
pub const BASIC: [PaperCell; 4] = [
    cell(0.93, 58),
    cell(0.766, 40),
    cell(0.64, 17),
    cell(0.785, 38),
];
/// Table I, SSL with confidence-based auto labeling.
pub const CONFIDENCE: [PaperCell; 4] = [
    cell(0.946, 27),
    cell(0.84, 21),
    cell(0.77, 13),
    cell(0.839, 21),
];
/// Table II, SSL with feature biasing (confidence-based labels and saliency weights).
pub const BIASING: [PaperCell; 4] = [
    cell(0.95, 18),
    cell(0.856, 14),
    cell(0.75, 10),
    cell(0.84, 18),
];

/// The paper's numbers for a row (`basic`, `confidence`, `confidence+saliency`), if it has any.
pub fn paper_row(row: &str) -> Option<&'static [PaperCell; 4]> {
    match row {
        "basic" => Some(&BASIC),
        "confidence" => Some(&CONFIDENCE),
        "confidence+saliency" => Some(&BIASING),
        _ => None,
    }
}

/// The paper column (0 for DS1 ... 3 for DS4) a dataset name refers to: the first `ds`
/// followed by a digit 1-4, in any case (`synth:ds2` -> 1, `DS1A` -> 0).
pub fn paper_column(dataset: &str) -> Option<usize> {
    let lower = dataset.to_ascii_lowercase();
    let bytes = lower.as_bytes();
    bytes.windows(3).find_map(|w| {
        (w[0] == b'd' && w[1] == b's' && (b'1'..=b'4').contains(&w[2]))
            .then(|| usize::from(w[2] - b'1'))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dataset_names_map_to_paper_columns() {
        for (name, column) in [
            ("synth:ds1", Some(0)),
            ("DS1A", Some(0)),
            ("labeled_lagr_data_640x480_DS4B", Some(3)),
            ("ds5", None),
            ("mine", None),
        ] {
            assert_eq!(paper_column(name), column, "{name}");
        }
        assert_eq!(paper_row("confidence").unwrap()[1].support_vectors, 21);
        assert_eq!(paper_row("basic+saliency"), None);
    }
}
