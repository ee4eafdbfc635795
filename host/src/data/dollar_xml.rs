//! The original $1 unistroke logs: `sNN/<speed>/<class>NN.xml`, `<Point X Y T>` with an absolute clock.

use std::fs;
use std::path::{Path, PathBuf};

use super::{DataError, Demo, Point};

/// Parses one log. `id` names it (normally its path below the data folder without `.xml`).
pub fn parse(path: &Path, id: &str, text: &str) -> Result<Demo, DataError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let doc = roxmltree::Document::parse(text)
        .map_err(|e| DataError::caused(path, Some(e.pos().row as usize), "not XML", e))?;
    let root = doc.root_element();
    let line_of = |n: roxmltree::Node| Some(doc.text_pos_at(n.range().start).row as usize);
    if root.tag_name().name() != "Gesture" {
        return Err(DataError::new(
            path,
            line_of(root),
            format!(
                "root element is <{}>, expected <Gesture>",
                root.tag_name().name()
            ),
        ));
    }
    let name = root
        .attribute("Name")
        .ok_or_else(|| DataError::new(path, line_of(root), "<Gesture> has no Name"))?;
    let label = name.trim_end_matches(|c: char| c.is_ascii_digit());
    if label.is_empty() {
        return Err(DataError::new(
            path,
            line_of(root),
            format!("gesture name {name:?} has no class part"),
        ));
    }
    let subject = root.attribute("Subject").map(|s| match s.parse::<u32>() {
        Ok(n) => format!("s{n:02}"),
        Err(_) => s.to_string(),
    });
    let mut points = Vec::new();
    let mut t0 = None;
    for node in root.children().filter(|n| n.has_tag_name("Point")) {
        let num = |attr: &str| -> Result<f64, DataError> {
            let v = node.attribute(attr).ok_or_else(|| {
                DataError::new(path, line_of(node), format!("<Point> has no {attr}"))
            })?;
            v.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    DataError::new(
                        path,
                        line_of(node),
                        format!("<Point> {attr}={v:?} is not a number"),
                    )
                })
        };
        let (x, y, t) = (num("X")?, num("Y")?, num("T")?);
        let t0 = *t0.get_or_insert(t);
        points.push(Point {
            x,
            y,
            t_ms: Some(t - t0),
        });
    }
    let demo = Demo {
        id: id.to_string(),
        subject,
        label: label.to_string(),
        concept: label.to_string(),
        points,
    };
    demo.validate().map_err(|e| DataError::new(path, None, e))?;
    Ok(demo)
}

/// Every `*.xml` below `dir`, following symbolic links to folders but never into a folder it is already
/// inside (a link back up would recurse for ever).
fn collect(dir: &Path, within: &mut Vec<PathBuf>, out: &mut Vec<PathBuf>) -> Result<(), DataError> {
    let real = fs::canonicalize(dir).map_err(|e| DataError::caused(dir, None, "resolving", e))?;
    if let Some(outer) = within.iter().find(|w| **w == real) {
        return Err(DataError::new(
            dir,
            None,
            format!(
                "a symbolic link loop: this folder is {}, which it is inside",
                outer.display()
            ),
        ));
    }
    within.push(real);
    let entries = fs::read_dir(dir).map_err(|e| DataError::caused(dir, None, "listing", e))?;
    for entry in entries {
        let p = entry
            .map_err(|e| DataError::caused(dir, None, "listing", e))?
            .path();
        if p.is_dir() {
            collect(&p, within, out)?;
        } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("xml")) {
            out.push(p);
        }
    }
    within.pop();
    Ok(())
}

/// Loads every `*.xml` under `dir`, in path order; ids are the paths below `dir` without the extension,
/// so two files whose names differ only in the extension's case (`a.xml`, `a.XML`) are refused.
pub fn load_dir(dir: &Path) -> Result<Vec<Demo>, DataError> {
    let mut files = Vec::new();
    collect(dir, &mut Vec::new(), &mut files)?;
    files.sort();
    if files.is_empty() {
        return Err(DataError::new(
            dir,
            None,
            "no .xml gesture logs in this folder",
        ));
    }
    let mut seen: std::collections::HashMap<String, PathBuf> = std::collections::HashMap::new();
    files
        .iter()
        .map(|f| {
            let text =
                fs::read_to_string(f).map_err(|e| DataError::caused(f, None, "reading", e))?;
            let rel = f.strip_prefix(dir).unwrap_or(f).with_extension("");
            let id = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy())
                .collect::<Vec<_>>()
                .join("/");
            if let Some(first) = seen.insert(id.clone(), f.clone()) {
                return Err(DataError::new(
                    f,
                    None,
                    format!("demo id {id:?} is also the id of {}", first.display()),
                ));
            }
            parse(f, &id, &text)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "\u{feff}<?xml version=\"1.0\"?>\n<Gesture Name=\"check03\" Subject=\"2\">\n  <Point X=\"1\" Y=\"2\" T=\"1000\" />\n  <Point X=\"3\" Y=\"5\" T=\"1012\" />\n</Gesture>";

    #[test]
    fn parses_a_log_with_bom_and_relative_time() {
        let d = parse(
            Path::new("s02/medium/check03.xml"),
            "s02/medium/check03",
            GOOD,
        )
        .unwrap();
        assert_eq!(d.label, "check");
        assert_eq!(d.subject.as_deref(), Some("s02"));
        assert_eq!(
            d.points[1],
            Point {
                x: 3.0,
                y: 5.0,
                t_ms: Some(12.0)
            }
        );
    }

    #[test]
    fn malformed_logs_name_file_line_and_problem() {
        let bad_num = GOOD.replace("Y=\"5\"", "Y=\"five\"");
        let e = parse(Path::new("g.xml"), "g", &bad_num).unwrap_err();
        assert_eq!(e.line, Some(4));
        assert!(e.to_string().contains("Y=\"five\" is not a number"), "{e}");
        let cut = &GOOD[..GOOD.len() - 12];
        let e = parse(Path::new("g.xml"), "g", cut).unwrap_err();
        assert!(e.to_string().starts_with("g.xml:"), "{e}");
        let wrong_root = GOOD.replace("Gesture", "Stroke");
        assert!(parse(Path::new("g.xml"), "g", &wrong_root)
            .unwrap_err()
            .to_string()
            .contains("expected <Gesture>"));
    }

    #[test]
    fn two_logs_with_one_id_are_refused_naming_both() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("check01.xml"), GOOD).unwrap();
        std::fs::write(dir.path().join("check01.XML"), GOOD).unwrap();
        let e = load_dir(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("demo id \"check01\" is also the id of") && e.contains("check01.XML"),
            "{e}"
        );
    }

    #[test]
    fn a_symbolic_link_loop_is_refused_not_followed() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("s01");
        std::fs::create_dir(&sub).unwrap();
        std::fs::write(sub.join("check01.xml"), GOOD).unwrap();
        std::os::unix::fs::symlink(dir.path(), sub.join("up")).unwrap();
        let e = load_dir(dir.path()).unwrap_err().to_string();
        assert!(e.contains("symbolic link loop"), "{e}");
        // A link to a folder elsewhere is followed.
        let other = tempfile::tempdir().unwrap();
        std::fs::write(other.path().join("x02.xml"), GOOD.replace("check03", "x02")).unwrap();
        std::fs::remove_file(sub.join("up")).unwrap();
        std::os::unix::fs::symlink(other.path(), sub.join("more")).unwrap();
        let ids: Vec<String> = load_dir(dir.path())
            .unwrap()
            .into_iter()
            .map(|d| d.id)
            .collect();
        assert_eq!(ids, ["s01/check01", "s01/more/x02"]);
    }
}
