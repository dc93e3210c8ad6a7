//! Figures as SVG or PNG: the report crate draws SVG; PNG is that SVG
//! rasterised by resvg with an embedded font (DejaVu Sans), so the text
//! renders on machines without any system font.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use resvg::{tiny_skia, usvg};

use crate::Failure;

/// Image format of a figure, from its file name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Scalable vector graphics (text as text).
    Svg,
    /// Raster image.
    Png,
}

/// The format a `--plot` path asks for; anything but `.svg` or `.png` is
/// unusable input (exit 2).
pub fn format_of(path: &Path, flag: &str) -> Result<Format, Failure> {
    if path == Path::new("-") {
        return Err(Failure::input(format!(
            "{flag} needs a file name ending in .svg or .png (a figure is not written to standard output)"
        )));
    }
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("svg") => Ok(Format::Svg),
        Some("png") => Ok(Format::Png),
        _ => Err(Failure::input(format!(
            "{flag} {}: the figure must be .svg or .png",
            path.display()
        ))),
    }
}

/// A temporary SVG path for a PNG's drawing, unique within the process.
fn scratch_svg() -> PathBuf {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    std::env::temp_dir().join(format!(
        "ctcr-figure-{}-{}.svg",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ))
}

/// Draws a figure into `path` in the format its extension names: `draw`
/// writes an SVG to the path it is given.
pub fn write<E: std::fmt::Display>(
    path: &Path,
    flag: &str,
    draw: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), Failure> {
    match format_of(path, flag)? {
        Format::Svg => draw(path).map_err(Failure::failed),
        Format::Png => {
            let tmp = scratch_svg();
            let drawn = draw(&tmp).map_err(Failure::failed);
            let svg = drawn.and_then(|()| {
                std::fs::read_to_string(&tmp).map_err(|e| {
                    Failure::failed(format!(
                        "cannot read the drawn figure {}: {e}",
                        tmp.display()
                    ))
                })
            });
            // Best effort: a leftover temporary file is harmless.
            let _ = std::fs::remove_file(&tmp);
            let png = rasterise(&svg?)
                .map_err(|e| Failure::failed(format!("cannot render {}: {e}", path.display())))?;
            std::fs::write(path, png)
                .map_err(|e| Failure::input(format!("cannot write {}: {e}", path.display())))
        }
    }
}

/// The font every figure's text is set in.
const FAMILY: &str = "DejaVu Sans";

/// Renders SVG text to PNG bytes at its own size, text in the embedded font
/// whatever family the SVG names.
pub fn rasterise(svg: &str) -> Result<Vec<u8>, String> {
    let mut fonts = usvg::fontdb::Database::new();
    fonts.load_font_data(dejavu::sans::regular().to_vec());
    fonts.set_sans_serif_family(FAMILY);
    fonts.set_serif_family(FAMILY);
    fonts.set_monospace_family(FAMILY);
    fonts.set_cursive_family(FAMILY);
    fonts.set_fantasy_family(FAMILY);
    let options = usvg::Options {
        font_family: FAMILY.into(),
        fontdb: Arc::new(fonts),
        ..usvg::Options::default()
    };
    let tree = usvg::Tree::from_str(svg, &options).map_err(|e| e.to_string())?;
    let size = tree.size().to_int_size();
    let mut pixmap = tiny_skia::Pixmap::new(size.width(), size.height())
        .ok_or_else(|| format!("an empty image ({}×{})", size.width(), size.height()))?;
    pixmap.fill(tiny_skia::Color::WHITE);
    resvg::render(&tree, tiny_skia::Transform::default(), &mut pixmap.as_mut());
    pixmap.encode_png().map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Dark pixels in a PNG's region (x0..x1, y0..y1).
    fn dark_pixels(png: &[u8], x0: u32, x1: u32, y0: u32, y1: u32) -> usize {
        let p = tiny_skia::Pixmap::decode_png(png).unwrap();
        let mut n = 0;
        for y in y0..y1 {
            for x in x0..x1 {
                let c = p.pixel(x, y).unwrap();
                if c.red() < 128 && c.green() < 128 && c.blue() < 128 {
                    n += 1;
                }
            }
        }
        n
    }

    #[test]
    fn text_is_drawn_with_the_embedded_font() {
        // Nothing but text: every dark pixel comes from glyphs.
        let svg = r#"<svg xmlns="http://www.w3.org/2000/svg" width="200" height="40"><text x="5" y="28" font-family="sans-serif" font-size="20" fill="black">α_c = 1.5°</text></svg>"#;
        let png = rasterise(svg).unwrap();
        assert!(dark_pixels(&png, 0, 200, 0, 40) > 100);
        // Without the text the image is blank.
        let blank = r#"<svg xmlns="http://www.w3.org/2000/svg" width="200" height="40"></svg>"#;
        assert_eq!(dark_pixels(&rasterise(blank).unwrap(), 0, 200, 0, 40), 0);
    }

    #[test]
    fn only_svg_and_png_are_accepted() {
        assert_eq!(
            format_of(Path::new("a.svg"), "--plot").unwrap(),
            Format::Svg
        );
        assert_eq!(
            format_of(Path::new("a.PNG"), "--plot").unwrap(),
            Format::Png
        );
        for bad in ["a.pdf", "a", "-"] {
            assert_eq!(format_of(Path::new(bad), "--plot").unwrap_err().code, 2);
        }
    }
}
