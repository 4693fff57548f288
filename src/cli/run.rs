//! What `replay`, `serve`, `record` and `bench` share: signals, the model, the pipeline, and
//! the summary of a run.

use anyhow::Context;
use inflink::daemon::FrameWait;
use inflink::estimate::dataset::ClaheChoice;
use inflink::estimate::model::{Model, default_model_path};
use inflink::pipeline::{Latency, LatencyReport, Pipeline, Settings, score::ScoreReport};
use inflink::source::Source;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// A flag set by SIGINT or SIGTERM; a second signal while stopping exits at once.
pub fn stop_on_signals() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // Registered first, so it sees the flag before this signal sets it.
        signal_hook::flag::register_conditional_shutdown(sig, 130, stop.clone())
            .context("installing the signal handler")?;
        signal_hook::flag::register(sig, stop.clone()).context("installing the signal handler")?;
    }
    Ok(stop)
}

/// The pipeline thread's way of waiting for frames, from a `--spin` flag.
pub fn frame_wait(spin: bool) -> FrameWait {
    if spin {
        FrameWait::Spin
    } else {
        FrameWait::Park
    }
}

/// Builds the pipeline for `source`: the given model, or the default one for its camera.
pub fn pipeline_for(
    source: &dyn Source,
    model: Option<&Path>,
    clahe: ClaheChoice,
    parallel_eyes: bool,
) -> anyhow::Result<(Pipeline, PathBuf)> {
    let info = source.info();
    let path = model.map_or_else(|| default_model_path(&info.header), Path::to_path_buf);
    let m = Model::load(&path).with_context(|| {
        if model.is_none() {
            "loading the default model (give one with --model, or train one with `inflink train`)"
                .to_string()
        } else {
            "loading the model".to_string()
        }
    })?;
    let settings = Settings {
        clahe,
        parallel_eyes,
    };
    let p = Pipeline::new(&info.header, info.kind, m, &path, settings)
        .with_context(|| format!("{}: cannot estimate from this source", info.path))?;
    Ok((p, path))
}

/// What a run did, for the summary.
#[derive(Debug, Serialize)]
pub struct RunSummary {
    /// The source.
    pub input: String,
    /// The model used.
    pub model: String,
    /// Frames the source gave.
    pub frames_in: u64,
    /// States made.
    pub states: u64,
    /// Frames dropped because the ring was full.
    pub dropped: u64,
    /// Frames rejected (wrong size).
    pub bad_frames: u64,
    /// States the consumer had no room for.
    pub dropped_states: u64,
    /// Wall time, seconds.
    pub seconds: f64,
    /// States per second.
    pub fps: f64,
    /// Latency per stage and end to end, microseconds.
    pub latency_us: LatencyReport,
    /// Errors against the recording's truth, when it has truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth: Option<ScoreReport>,
    /// Damage found in the input.
    pub problems: Vec<String>,
}

impl RunSummary {
    /// Collects the summary of a finished engine.
    pub fn new(
        shared: &inflink::daemon::Shared,
        pipeline: Option<&Pipeline>,
        model: &Path,
        e2e: &Latency,
        seconds: f64,
    ) -> Self {
        use std::sync::atomic::Ordering::Relaxed;
        let c = &shared.counters;
        let mut latency_us = pipeline.map(|p| p.latency().report()).unwrap_or_default();
        latency_us.push("end_to_end", e2e.percentiles());
        let truth = pipeline
            .map(|p| p.score().report())
            .filter(|r| r.frames > 0);
        let states = c.processed.load(Relaxed);
        Self {
            input: shared.info.path.clone(),
            model: model.display().to_string(),
            frames_in: c.frames_in.load(Relaxed),
            states,
            dropped: c.dropped_ring.load(Relaxed),
            bad_frames: c.bad_frames.load(Relaxed),
            dropped_states: c.dropped_states.load(Relaxed),
            seconds,
            fps: if seconds > 0.0 {
                states as f64 / seconds
            } else {
                0.0
            },
            latency_us,
            truth,
            problems: shared.source_problems(),
        }
    }

    /// The summary for people.
    pub fn text(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{}: {} states from {} frames in {:.2} s ({:.0} frames/s); {} dropped, {} bad",
            self.input,
            self.states,
            self.frames_in,
            self.seconds,
            self.fps,
            self.dropped,
            self.bad_frames
        );
        let _ = writeln!(s, "  model {}", self.model);
        // Stages with nothing measured get no row, and no rows no header (a recording
        // damaged before its first frame).
        let mut rows = self
            .latency_us
            .0
            .iter()
            .filter(|(_, p)| p.count > 0)
            .peekable();
        if rows.peek().is_some() {
            let _ = writeln!(s, "  latency, us      p50      p90      p99      max");
        }
        for (name, p) in rows {
            let _ = writeln!(
                s,
                "    {name:<11} {:>8.1} {:>8.1} {:>8.1} {:>8.1}",
                p.p50, p.p90, p.p99, p.max
            );
        }
        if let Some(t) = &self.truth {
            let _ = writeln!(
                s,
                "  against truth ({} frames): deflection RMSE {:.3} mm, tip EE {:.3} mm (max {:.3} mm)",
                t.frames,
                t.rmse * 1e3,
                t.ee * 1e3,
                t.ee_max * 1e3
            );
            if t.contacts > 0 || t.false_alarms > 0 {
                // Errors exist only over detected contacts: with none, say so rather than NaN.
                let errors = if t.detected > 0 {
                    format!(
                        "location error {:.1} mm, direction {:.1} deg",
                        t.location * 1e3,
                        t.direction.to_degrees()
                    )
                } else {
                    "no contact detected to measure errors on".to_string()
                };
                let _ = writeln!(
                    s,
                    "  contacts: {}/{} detected, {} false alarms; {errors}",
                    t.detected, t.contacts, t.false_alarms,
                );
            }
        }
        for p in &self.problems {
            let _ = writeln!(s, "  problem: {p}");
        }
        s
    }
}
