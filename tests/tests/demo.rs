//! The main job end to end: `marionette demo --quick` (teach a fold over the serial link, recall it through
//! the device, babble two concepts through hil-sim's plant and camera, perform them, recognise them), then
//! its report: every SVG it references parses as SVG, every SVG it wrote is referenced, and report.json
//! carries the performances.

use marionette_tests::{marionette, ok, relational};

#[test]
fn the_main_job_teaches_recalls_babbles_performs_and_reports_with_pictures() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("demo");
    let out = ok(
        marionette()
            .arg("demo")
            .arg("--quick")
            .arg("--data")
            .arg(relational())
            .arg("--out")
            .arg(&out_dir)
            .output()
            .unwrap(),
        "demo --quick",
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{stdout}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("the robot guesses"),
        "no line per demo without --verbose: {stderr}"
    );

    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("report.json")).unwrap()).unwrap();
    assert!(report["elapsed_seconds"].as_f64().unwrap() > 0.0);
    assert!(
        report["recall"]["accuracy"].as_f64().unwrap() > 0.8,
        "{report}"
    );
    let performances = report["performances"].as_array().unwrap();
    assert_eq!(performances.len(), 2, "--quick performs two concepts");
    for p in performances {
        let concept = p["concept"].as_str().unwrap();
        let e = p["rms_error_fraction"].as_f64().unwrap();
        assert!(e.is_finite() && e < 0.2, "{concept}: {e}");
        assert!(p["robot_seconds_babbling"].as_f64().unwrap() > 0.0);
        assert!(p.get("recognized_as").is_some());
    }

    let md = std::fs::read_to_string(out_dir.join("report.md")).unwrap();
    let referenced: Vec<&str> = md
        .split("](")
        .skip(1)
        .filter_map(|rest| rest.split(')').next())
        .filter(|r| r.ends_with(".svg"))
        .collect();
    // Figure 8 for each concept, the plant at rest and mid-gesture for each.
    assert_eq!(referenced.len(), 2 + 1 + 2, "{md}");
    for file in &referenced {
        let text = std::fs::read_to_string(out_dir.join(file))
            .unwrap_or_else(|e| panic!("{file}, referenced from report.md: {e}"));
        let doc = roxmltree::Document::parse(&text)
            .unwrap_or_else(|e| panic!("{file} is not well-formed XML: {e}"));
        let root = doc.root_element();
        assert_eq!(root.tag_name().name(), "svg", "{file}");
        assert_eq!(
            root.tag_name().namespace(),
            Some("http://www.w3.org/2000/svg"),
            "{file}"
        );
        assert!(
            root.descendants()
                .any(|n| matches!(n.tag_name().name(), "polyline" | "line" | "circle" | "path")),
            "{file} draws nothing"
        );
    }
    for entry in std::fs::read_dir(&out_dir).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().to_string();
        if name.ends_with(".svg") {
            assert!(
                referenced.contains(&name.as_str()),
                "{name} is not referenced from report.md"
            );
        }
    }
}
