//! The options of commands that read captures and dumps as well as recordings.

use anyhow::Context;
use clap::Args;
use inflink::frame::PixelLayout;
use inflink::recording::import::{ImportOptions, ModeSpec, UsbAddress};
use std::path::PathBuf;

/// How to read a usbmon capture or a V4L2 dump (ignored for recordings, which say it all).
#[derive(Debug, Clone, Args)]
pub struct ImportArgs {
    /// The camera's address in a usbmon capture, BUS.ADDR as lsusb shows it (default: found
    /// from the descriptors in the capture, else from its traffic).
    #[arg(long, value_name = "BUS.ADDR", help_heading = "Captures and dumps")]
    device: Option<UsbAddress>,
    /// Frame size WxH (pixels per eye; YUY2 pixels for the stereo cameras), optionally @FPS,
    /// when the capture or dump does not say it (a v4l2-ctl --stream-to dump never does).
    #[arg(long, value_name = "WxH[@FPS]", help_heading = "Captures and dumps")]
    mode: Option<ModeSpec>,
    /// Pixel layout: y8i (LM-010), rows (Ultraleap 2936 devices), gray8 or rgb24 (default:
    /// from the camera's USB id, else y8i).
    #[arg(long, value_parser = parse_layout, help_heading = "Captures and dumps")]
    layout: Option<PixelLayout>,
    /// Camera calibration for a capture or dump (which carries none): a recording made with
    /// the camera, or a calibration JSON file (default: inflink's stereo calibration for
    /// 640x240 eyes).
    #[arg(long, value_name = "FILE", help_heading = "Captures and dumps")]
    calibration: Option<PathBuf>,
}

fn parse_layout(s: &str) -> Result<PixelLayout, String> {
    PixelLayout::from_name(s).ok_or_else(|| format!("\"{s}\" is not y8i, rows, gray8 or rgb24"))
}

impl ImportArgs {
    /// The import options, with inflink's default rig when no calibration is given.
    pub fn options(&self) -> anyhow::Result<ImportOptions> {
        let mut options = ImportOptions {
            device: self.device,
            mode: self.mode,
            layout: self.layout,
            default_rig: true,
            ..ImportOptions::default()
        };
        if let Some(path) = &self.calibration {
            let (cal, geometry) = inflink::config::load_calibration(path)
                .map_err(anyhow::Error::msg)
                .with_context(|| format!("--calibration {}", path.display()))?;
            options.calibration = Some(cal);
            options.geometry = geometry;
        }
        Ok(options)
    }
}
