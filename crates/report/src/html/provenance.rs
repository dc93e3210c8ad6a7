//! Provenance: every input file with its size and SHA-256, so a reader can
//! check that the report describes exactly the files at hand.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::doc::{Html, Table};
use super::sha256::file_digest;
use super::REPORT_FILE;

/// One input file.
#[derive(Debug, Clone)]
pub(crate) struct FileEntry {
    /// Path as shown (relative to the report's folder where it lies inside).
    pub shown: String,
    /// Size (bytes) and SHA-256, or why the file could not be read.
    pub digest: Result<(u64, String), String>,
}

/// Every regular file under `root`, sorted by path, except reports (at
/// any depth: a recording's own report is no input) and temporary files
/// (names starting with '.'); at most `limit` files.
pub(crate) fn files_under(root: &Path, limit: usize) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&dir) else {
            continue;
        };
        let mut entries: Vec<PathBuf> = rd.filter_map(|e| e.ok()).map(|e| e.path()).collect();
        entries.sort();
        for p in entries {
            let name = p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            if name.starts_with('.') || name == REPORT_FILE {
                continue;
            }
            // Symbolic links are not followed: a loop cannot hang the report.
            let Ok(meta) = std::fs::symlink_metadata(&p) else {
                continue;
            };
            if meta.is_dir() {
                stack.push(p);
            } else if meta.is_file() && out.len() < limit {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// Digests of `files`, shown relative to `root` when inside it.
pub(crate) fn entries(root: &Path, files: &[PathBuf]) -> Vec<FileEntry> {
    files
        .iter()
        .map(|f| FileEntry {
            shown: f
                .strip_prefix(root)
                .map(|r| r.display().to_string())
                .unwrap_or_else(|_| f.display().to_string()),
            digest: file_digest(f).map_err(|e| e.to_string()),
        })
        .collect()
}

/// The provenance table: path, size, SHA-256, and the other files with the
/// same content (e.g. a settled tube's final recordings and the round they
/// copy).
pub(crate) fn table(entries: &[FileEntry]) -> Html {
    let mut by_digest: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for e in entries {
        if let Ok((_, hex)) = &e.digest {
            by_digest.entry(hex).or_default().push(&e.shown);
        }
    }
    let mut t = Table::new(&["file", "size (bytes)", "SHA-256", "same content as"]);
    for e in entries {
        match &e.digest {
            Ok((size, hex)) => {
                let same: Vec<&str> = by_digest
                    .get(hex.as_str())
                    .map(|v| v.iter().copied().filter(|s| *s != e.shown).collect())
                    .unwrap_or_default();
                t.row(vec![
                    Html::text(&e.shown),
                    Html::raw(format!("<span class=\"num\">{size}</span>")),
                    Html::raw(format!("<span class=\"hash\">{hex}</span>")),
                    Html::text(same.join(", ")),
                ]);
            }
            Err(why) => {
                t.row(vec![
                    Html::text(&e.shown),
                    Html::text("–"),
                    Html::text(format!("unreadable: {why}")),
                    Html::default(),
                ]);
            }
        }
    }
    t.html()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every file is listed with its size and digest, the report itself and
    /// temporary files are not, and copies name each other.
    #[test]
    fn files_are_listed_with_digests_and_copies_are_named() {
        let d = tempfile::tempdir().unwrap();
        let r = d.path();
        std::fs::create_dir_all(r.join("tube1/round1")).unwrap();
        std::fs::write(r.join("tube1/round1/joint.csv"), "abc").unwrap();
        std::fs::write(r.join("tube1/joint.csv"), "abc").unwrap();
        std::fs::write(r.join("session.toml"), "x = 1\n").unwrap();
        std::fs::write(r.join(REPORT_FILE), "old").unwrap();
        std::fs::write(r.join(".result.json.tmp"), "t").unwrap();
        let files = files_under(r, 100);
        let shown: Vec<String> = entries(r, &files).into_iter().map(|e| e.shown).collect();
        assert_eq!(
            shown,
            ["session.toml", "tube1/joint.csv", "tube1/round1/joint.csv"]
        );
        let html = table(&entries(r, &files));
        let s = html.as_str();
        assert!(s.contains("ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"));
        // Each copy names the other.
        assert!(s.contains("<td>tube1/joint.csv</td></tr>"), "{s}");
        assert!(s.contains("<td>tube1/round1/joint.csv</td></tr>"), "{s}");
        assert_eq!(files_under(r, 1).len(), 1);
    }
}
