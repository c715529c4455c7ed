//! `dfc batch` (issue 17), the real binary on the shipped demo and multiway data: records with and
//! without ground truth, resuming, independence of the thread count, and bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn dfc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dfc")).args(args).output().unwrap()
}

fn data(rel: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data").join(rel).display().to_string()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

fn records(text: &str) -> Vec<Value> {
    text.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// A record's data without its timings (the only fields that vary between runs).
fn untimed(v: &Value) -> Value {
    let mut d = v["data"].clone();
    d.as_object_mut().unwrap().remove("timings_ms");
    d
}

/// A manifest of three pairs of the shipped fragments, no ground truth: name, source, target.
fn manifest(dir: &Path) -> PathBuf {
    let (c0, c1) = (data("demo/cloud_bin_0.ply"), data("demo/cloud_bin_1.ply"));
    let (c4, c10) =
        (data("multiway/redkitchen4/cloud_bin_4.ply"), data("multiway/redkitchen4/cloud_bin_10.ply"));
    let text = format!("name\tsource\ttarget\nk_0_1\t{c1}\t{c0}\nk_0_4\t{c4}\t{c0}\nk_1_10\t{c10}\t{c1}\n");
    let p = dir.join("pairs.tsv");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn batch_without_ground_truth_resumes_and_does_not_depend_on_threads() {
    let dir = tempfile::tempdir().unwrap();
    let m = manifest(dir.path());
    let out = dir.path().join("results.jsonl");
    let (m, out_s) = (m.to_str().unwrap(), out.to_str().unwrap());
    let o = dfc(&["batch", m, "--preset", "indoor", "--out", out_s, "--threads", "2", "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let summary = records(&String::from_utf8_lossy(&o.stdout));
    assert_eq!(summary.len(), 1);
    assert_eq!(summary[0]["type"], "batch");
    assert_eq!(summary[0]["data"]["registered"], 3);
    let first = std::fs::read_to_string(&out).unwrap();
    let recs = records(&first);
    let names: Vec<&str> = recs.iter().map(|r| r["data"]["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["k_0_1", "k_0_4", "k_1_10"], "manifest order");
    for r in &recs {
        assert_eq!(r["type"], "pair");
        let d = &r["data"];
        assert_eq!(d["schema_version"], dfc_core::report::SCHEMA_VERSION);
        assert_eq!(d["target_from_source"].as_array().unwrap().len(), 4);
        assert!(d["verified"].is_boolean() && d["timings_ms"]["total"].as_f64().unwrap() > 0.0, "{d}");
        assert!(d["timings_ms"]["load"].as_f64().unwrap() > 0.0, "{d}");
        assert!(d["gt"].is_null() && d["success"].is_null() && d["dataset"].is_null(), "{d}");
    }
    assert_eq!(recs[0]["data"]["verified"], true, "the demo pair registers");
    assert_eq!(recs[0]["data"]["source"], data("demo/cloud_bin_1.ply"));
    assert_eq!(recs[0]["data"]["target"], data("demo/cloud_bin_0.ply"));

    // A second run skips every pair and leaves the file as it was.
    let o = dfc(&["batch", m, "--preset", "indoor", "--out", out_s]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains("0 registered now, 3 already"), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), first);

    // A run killed while writing its last record: that pair is redone, the others skipped.
    let cut = first.trim_end().rfind('\n').unwrap() + 40;
    std::fs::write(&out, &first[..cut]).unwrap();
    let o = dfc(&["batch", m, "--preset", "indoor", "--out", out_s]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("incomplete") && stderr(&o).contains("1 registered now, 2 already"),
        "{}",
        stderr(&o)
    );
    let again = records(&std::fs::read_to_string(&out).unwrap());
    assert_eq!(again.len(), 3);
    assert_eq!(untimed(&again[2]), untimed(&recs[2]), "the redone pair gets the same record");

    // One thread, records on stdout: the same records.
    let o = dfc(&["batch", m, "--preset", "indoor", "--threads", "1"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let one = records(&String::from_utf8_lossy(&o.stdout));
    assert_eq!(one.iter().map(untimed).collect::<Vec<_>>(), recs.iter().map(untimed).collect::<Vec<_>>());
}

#[test]
fn batch_scores_ground_truth_as_eval_does() {
    let m = data("demo/pairs.tsv");
    let o = dfc(&["batch", &m]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let batch = records(&String::from_utf8_lossy(&o.stdout));
    let o = dfc(&["eval", &m, "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let eval: Vec<Value> =
        records(&String::from_utf8_lossy(&o.stdout)).into_iter().filter(|r| r["type"] == "pair").collect();
    assert_eq!(batch.len(), eval.len());
    for (b, e) in batch.iter().zip(&eval) {
        let (mut b, e) = (untimed(b), untimed(e));
        assert_eq!(b["gt"]["num_inliers"], e["gt"]["num_inliers"]);
        assert!(b["gt"]["re_deg"].as_f64().unwrap() < 15.0, "{b}");
        assert_eq!(b["success"], true, "{b}");
        // The same fields as eval's pair record, plus the two files.
        let o = b.as_object_mut().unwrap();
        assert!(o.remove("source").is_some() && o.remove("target").is_some());
        assert_eq!(b, e);
    }
}

#[test]
fn batch_bad_input_exits_2_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let m = dir.path().join("pairs.tsv");
    let ms = m.to_str().unwrap();
    let good = data("demo/cloud_bin_0.ply");
    // A column no manifest has, a header without target, a cloud that does not exist.
    for (text, want) in [
        (format!("name\tsource\ttarget\tvoxel\na\t{good}\t{good}\t0.05\n"), "unknown column `voxel`"),
        (format!("name\tsource\na\t{good}\n"), "no `target` column"),
        (format!("name\tsource\ttarget\na\t{good}\tmissing.ply\n"), "its target cloud is not a file"),
        ("name\tsource\ttarget\n".to_string(), "holds no pairs"),
    ] {
        std::fs::write(&m, text).unwrap();
        let o = dfc(&["batch", ms]);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains(want) && stderr(&o).contains("pairs.tsv"), "{want}: {}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
    }
    // A cloud that cannot be read: an error record for its pair, the others registered, exit 2;
    // a new run retries it only.
    let bad = dir.path().join("bad.ply");
    std::fs::write(&bad, b"ply\nformat ascii 1.0\nelement vertex 2\nend_header\n").unwrap();
    let text = format!(
        "name\tsource\ttarget\nok\t{}\t{good}\nbad\t{}\t{good}\n",
        data("demo/cloud_bin_1.ply"),
        bad.display()
    );
    std::fs::write(&m, text).unwrap();
    let out = dir.path().join("r.jsonl");
    let outs = out.to_str().unwrap();
    let o = dfc(&["batch", ms, "--preset", "indoor", "--out", outs]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("1 of 2 pairs could not be registered") && stderr(&o).contains("bad.ply"),
        "{}",
        stderr(&o)
    );
    let recs = records(&std::fs::read_to_string(&out).unwrap());
    assert_eq!(recs.iter().map(|r| r["type"].as_str().unwrap()).collect::<Vec<_>>(), ["pair", "error"]);
    assert!(recs[1]["data"]["error"].as_str().unwrap().contains("bad.ply"), "{}", recs[1]);
    let o = dfc(&["batch", ms, "--preset", "indoor", "--out", outs]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("0 registered now, 1 already"), "{}", stderr(&o));
    // An output file that is not JSON Lines is not overwritten.
    std::fs::write(&out, "not json\n{}\n").unwrap();
    let o = dfc(&["batch", ms, "--out", outs]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("line 1 is not a JSON record") && stderr(&o).contains("r.jsonl"),
        "{}",
        stderr(&o)
    );
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "not json\n{}\n");
}
