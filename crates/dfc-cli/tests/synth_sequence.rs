//! `dfc synth --kind indoor --sequence N`, run as the real binary in a temporary folder.

use std::process::{Command, Output};

fn dfc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dfc")).args(args).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

#[test]
fn synth_sequence_writes_a_deterministic_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for (out, threads) in [(&a, "1"), (&b, "2")] {
        let o = dfc(&[
            "--threads",
            threads,
            "--json",
            "synth",
            "--kind",
            "indoor",
            "--sequence",
            "3",
            "--frames-per-fragment",
            "3",
            "--seed",
            "5",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["type"], "synth");
        assert_eq!(v["data"]["sequence"], 3);
        assert_eq!(v["data"]["frames_per_fragment"], 3);
        assert_eq!(v["data"]["pairs"], 3);
        assert!(v["data"]["odometry_min_overlap"].as_f64().unwrap() >= 0.3, "{v}");
    }
    for file in
        ["sequence.tsv", "overlaps.tsv", "clouds/frag_000.ply", "clouds/frag_001.ply", "clouds/frag_002.ply"]
    {
        assert_eq!(std::fs::read(a.join(file)).unwrap(), std::fs::read(b.join(file)).unwrap(), "{file}");
    }
    let manifest = std::fs::read_to_string(a.join("sequence.tsv")).unwrap();
    let lines: Vec<&str> = manifest.lines().collect();
    assert_eq!(lines[0], "name\tcloud\tworld_from_fragment");
    assert!(
        lines[1]
            .starts_with("frag_000\tclouds/frag_000.ply\t1.000000000 0.000000000 0.000000000 0.000000000 ")
    );
    assert_eq!(lines.len(), 4);
    let overlaps = std::fs::read_to_string(a.join("overlaps.tsv")).unwrap();
    assert_eq!(overlaps.lines().next(), Some("i\tj\toverlap"));
    assert_eq!(overlaps.lines().count(), 4);

    let x = dir.path().join("x");
    let x = x.to_str().unwrap();
    for bad in [
        vec!["synth", "--kind", "object", "--sequence", "3", "--out", x],
        vec!["synth", "--kind", "outdoor", "--sequence", "3", "--out", x],
        vec!["synth", "--kind", "indoor", "--sequence", "1", "--out", x],
        vec!["synth", "--kind", "indoor", "--sequence", "3", "--pairs", "2", "--out", x],
        vec!["synth", "--kind", "indoor", "--sequence", "3", "--frames-per-fragment", "0", "--out", x],
        vec!["synth", "--kind", "indoor", "--pairs", "2", "--frames-per-fragment", "5", "--out", x],
    ] {
        let o = dfc(&bad);
        assert_eq!(o.status.code(), Some(2), "{bad:?}: {}", stderr(&o));
    }
    let o = dfc(&["synth", "--kind", "object", "--sequence", "3", "--out", x]);
    assert!(stderr(&o).contains("--sequence needs --kind indoor"), "{}", stderr(&o));
}
