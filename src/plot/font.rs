//! The font of every label: DejaVu Sans from the system, or the file named by FUZZYLOOP_FONT.

use anyhow::{anyhow, Result};
use plotters::style::FontStyle;
use std::sync::OnceLock;

pub(super) const FONT_CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

pub(crate) fn ensure_font() -> Result<()> {
    static FONT: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let env = std::env::var("FUZZYLOOP_FONT").ok();
        let paths: Vec<&str> = env.as_deref().into_iter().chain(FONT_CANDIDATES.iter().copied()).collect();
        for p in &paths {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                return plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                    .map_err(|_| format!("{p} is not a usable TrueType font"));
            }
        }
        Err(format!(
            "no font for plot labels: tried {}; install one (apt-get install fonts-dejavu-core) or set FUZZYLOOP_FONT",
            paths.join(", ")
        ))
    })
    .clone()
    .map_err(|e| anyhow!(e))
}
