//! Subcommands of the `inflink` binary: each parses its own arguments and calls the library.

/// Like `println!`, but returns the error (a closed pipe ends the command quietly in `main`)
/// instead of panicking.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*)?
    }};
}

pub mod bench;
pub mod convert;
pub mod draw;
pub mod eval;
pub mod features;
pub mod import;
pub mod info;
pub mod plot;
pub mod query;
pub mod record;
pub mod replay;
pub mod run;
pub mod serve;
pub mod sim;
pub mod train;

use anyhow::Context;
use inflink::outfile::OutputFile;
use std::io::Write;

/// A unit enum value's name as the files and JSON spell it (its serde name, `_` as a space),
/// for text output: the Rust variant names are not the user's words.
pub fn name_of<T: serde::Serialize + std::fmt::Debug>(v: &T) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s.replace('_', " "),
        _ => format!("{v:?}"),
    }
}

/// Sends log lines to stderr at `level` (`error` to `trace`) and above, unless `RUST_LOG` says
/// otherwise.
pub fn init_logging(level: &str) {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| level.into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .init();
}
use std::path::Path;

/// Writes an 8-bit gray or RGB image as a PNG, atomically.
pub fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    rgb: bool,
    pixels: &[u8],
    force: bool,
) -> anyhow::Result<()> {
    use image::ImageEncoder;
    let mut out = OutputFile::create(path, force)?;
    let color = if rgb {
        image::ExtendedColorType::Rgb8
    } else {
        image::ExtendedColorType::L8
    };
    {
        let mut w = std::io::BufWriter::new(out.file());
        image::codecs::png::PngEncoder::new(&mut w)
            .write_image(pixels, width, height, color)
            .with_context(|| format!("{}: encoding PNG", path.display()))?;
        w.flush()
            .with_context(|| format!("{}: writing", path.display()))?;
    }
    out.commit()?;
    Ok(())
}

/// A progress bar on stderr for `len` frames of work.
pub fn progress(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}

/// A spinner-like bar for work of unknown length, counting `unit`s.
pub fn counter(what: &str, unit: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{msg}} {{spinner}} {{pos}} {unit}, {{elapsed}}"
        ))
        .expect("valid template"),
    );
    bar.set_message(what.to_string());
    bar
}
