//! docs/METRICS.md against a real server's `/metrics`: every metric the server exports,
//! with each of its labels, is on the page, and the page lists no metric the server does
//! not export.

use std::collections::{BTreeMap, BTreeSet};

use farsight_core::pipeline::FrameLimits;
use farsight_server::service::workers::pipeline_factory;
use farsight_tests::{start_with, test_config, with_zenoh_listener, within};

/// Each metric of a Prometheus text exposition: its type and the label names of its
/// samples (a histogram's `_bucket`, `_sum` and `_count` samples count as its own).
fn exported(text: &str) -> BTreeMap<String, (String, BTreeSet<String>)> {
    let mut metrics: BTreeMap<String, (String, BTreeSet<String>)> = BTreeMap::new();
    for line in text.lines() {
        if let Some(declared) = line.strip_prefix("# TYPE ") {
            let (name, kind) = declared.split_once(' ').expect("# TYPE name type");
            metrics.insert(name.to_owned(), (kind.to_owned(), BTreeSet::new()));
        } else if !line.starts_with('#') && !line.is_empty() {
            let name_end = line.find(['{', ' ']).expect("a sample line");
            let sample = &line[..name_end];
            let family = metrics
                .keys()
                .find(|name| {
                    sample == name.as_str()
                        || ["_bucket", "_sum", "_count"]
                            .iter()
                            .any(|suffix| sample == format!("{name}{suffix}"))
                })
                .cloned()
                .unwrap_or_else(|| panic!("sample {sample} before its # TYPE line"));
            if let Some(labels) = line[name_end..].strip_prefix('{') {
                let labels = &labels[..labels.find('}').expect("closed labels")];
                for pair in labels.split(',') {
                    let (label, _) = pair.split_once('=').expect("label=value");
                    metrics.get_mut(&family).unwrap().1.insert(label.to_owned());
                }
            }
        }
    }
    metrics
}

/// docs/METRICS.md's table: each metric with its type and the labels of its row.
fn documented() -> BTreeMap<String, (String, BTreeSet<String>)> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/METRICS.md");
    let text = std::fs::read_to_string(path).unwrap();
    let mut rows = BTreeMap::new();
    for line in text.lines().filter(|l| l.starts_with("| `farsight_")) {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        // "", metric, type, labels, meaning, ""
        assert!(cells.len() >= 6 && !cells[4].is_empty(), "row {line}");
        let labels = cells[3]
            .split(',')
            .map(|l| l.trim().trim_matches('`'))
            .filter(|l| !l.is_empty())
            .map(str::to_owned)
            .collect();
        rows.insert(
            cells[1].trim_matches('`').to_owned(),
            (cells[2].to_owned(), labels),
        );
    }
    rows
}

#[tokio::test(flavor = "multi_thread")]
async fn every_exported_metric_is_documented() {
    // Zenoh on and a recording, so that every metric there is gets exported.
    let (mut config, endpoint) = with_zenoh_listener(test_config(1));
    let recording =
        std::env::temp_dir().join(format!("farsight-metrics-doc-{}.mcap", std::process::id()));
    config.record = Some(recording.clone());
    let server = start_with(
        config,
        pipeline_factory(FrameLimits::default()),
        Some(endpoint),
    )
    .await;
    let response = within(
        "GET /metrics",
        reqwest::get(format!("{}/metrics", server.url())),
    )
    .await
    .unwrap();
    assert!(response.status().is_success());
    let text = within("the metrics text", response.text()).await.unwrap();
    server.shutdown().await;
    let _ = std::fs::remove_file(&recording);

    let exported = exported(&text);
    let documented = documented();
    assert!(exported.len() >= 10, "{text}");
    for (name, (kind, labels)) in &exported {
        let Some((doc_kind, doc_labels)) = documented.get(name) else {
            panic!("docs/METRICS.md lacks {name} ({kind})");
        };
        assert_eq!(doc_kind, kind, "docs/METRICS.md: the type of {name}");
        assert_eq!(doc_labels, labels, "docs/METRICS.md: the labels of {name}");
    }
    for name in documented.keys() {
        assert!(
            exported.contains_key(name),
            "docs/METRICS.md lists {name}, which the server does not export"
        );
    }
}
