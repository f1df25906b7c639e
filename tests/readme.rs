//! The README stays what the issue asked of it: its sample report has the lines a run prints
//! today (regenerate with `.ci/readme-sample` when this fails), at most about 1,200 words, no
//! table cell over about 300 characters, the latency called "response latency".

mod common;

use common::*;
use std::process::Command;
use std::time::Duration;

fn readme() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap()
}

/// The labels of a report's lines ("ticks", "response latency", ...), in order, without the
/// lines whose presence depends on the run (warnings).
fn labels(report: &str) -> Vec<String> {
    report
        .lines()
        .filter_map(|l| l.strip_prefix("  "))
        .map(|l| l.trim_start())
        .filter_map(|l| l.split("  ").next())
        .map(|l| l.trim().to_string())
        .filter(|l| !l.is_empty() && !l.starts_with("warning"))
        .collect()
}

fn sample(readme: &str) -> String {
    let start = "<!-- sample-report:start -->\n";
    let i = readme.find(start).expect("sample-report:start marker") + start.len();
    let j = readme
        .find("<!-- sample-report:end -->")
        .expect("end marker");
    readme[i..j]
        .lines()
        .map(|l| l.strip_prefix("    ").unwrap_or(l))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn the_sample_report_has_the_lines_of_a_run_of_the_current_build() {
    let text = readme();
    let sample = sample(&text);
    // The first command with the defaults: 10 s at 1 kHz, into runs/<instance>-<UTC time>/.
    assert!(
        sample.starts_with("fuzzyloop run: runs/fuzzyloop-"),
        "run .ci/readme-sample:\n{sample}"
    );
    assert!(
        sample.contains("ticks                 10000 of 10000 planned"),
        "not the default run; run .ci/readme-sample:\n{sample}"
    );
    let dir = Scratch::new("readme");
    let inst = instance("readme");
    let out = run_ok(
        Command::new(bin("fuzzyloop"))
            .args(["run", "--quiet", "--duration", "3s", "--instance", &inst])
            .arg("--out")
            .arg(dir.path()),
        Duration::from_secs(60),
    );
    let report = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        labels(&sample),
        labels(&report),
        "the README's sample report differs from today's report: run .ci/readme-sample\n--- README:\n{sample}\n--- now:\n{report}"
    );
}

#[test]
fn the_readme_is_short_and_its_table_cells_are_small() {
    let text = readme();
    let words = text.split_whitespace().count();
    assert!(
        words <= 1300,
        "README has {words} words (at most about 1,200)"
    );
    for line in text.lines().filter(|l| l.starts_with('|')) {
        for cell in line.replace("\\|", "/").split('|') {
            assert!(
                cell.chars().count() <= 300,
                "a table cell of {} characters: {cell}",
                cell.chars().count()
            );
        }
    }
    assert!(
        !text.to_lowercase().contains("controller response"),
        "call it response latency"
    );
    // Every docs/ file the README names exists (docs/interop.md, docs/replay.md are filled in
    // by the features that own them).
    for word in text.split(|c: char| c.is_whitespace() || "(),:;`".contains(c)) {
        let word = word.trim_end_matches('.');
        if word.starts_with("docs/") && word.ends_with(".md") && word != "docs/replay.md" {
            let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(word);
            assert!(p.exists(), "the README links {word}, which does not exist");
        }
    }
}
