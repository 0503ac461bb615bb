//! The table of `epochs.csv` columns in docs/metrics.md lists exactly the columns the learner writes, in
//! file order (the columns come from `EpochRow`; `sr_test_type1…5` stands for five columns).

use imagine_common::metrics::EpochRow;
use imagine_common::metrics::rows::header_of;

/// The column names of the first cells of the `epochs.csv` table of docs/metrics.md.
fn readme_columns() -> Vec<String> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/metrics.md");
    let text = std::fs::read_to_string(path).expect("docs/metrics.md beside the workspace");
    let start = text
        .find("**`runs/<id>/metrics/epochs.csv`**")
        .expect("docs/metrics.md has the epochs.csv section");
    let mut names = Vec::new();
    for line in text[start..].lines().skip(1) {
        if line.trim().is_empty() && !names.is_empty() {
            break;
        }
        let Some(first) = line.strip_prefix('|').and_then(|l| l.split('|').next()) else {
            continue;
        };
        // Backticked spans of the first cell, each "a, b, c".
        for span in first.split('`').skip(1).step_by(2) {
            for name in span.split(',').map(str::trim).filter(|n| !n.is_empty()) {
                match name.split_once('…') {
                    Some((head, last)) => {
                        let stem = head.trim_end_matches(|c: char| c.is_ascii_digit());
                        let from: u32 = head[stem.len()..].parse().expect("a numbered range");
                        let to: u32 = last.parse().expect("a numbered range");
                        names.extend((from..=to).map(|k| format!("{stem}{k}")));
                    }
                    None => names.push(name.to_string()),
                }
            }
        }
    }
    names.retain(|n| n != "column");
    names
}

#[test]
fn the_readme_documents_every_epochs_csv_column_in_file_order() {
    assert_eq!(readme_columns(), header_of::<EpochRow>());
}
