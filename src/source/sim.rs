//! The simulator as a live source: renders a scenario frame by frame at a set rate.
//!
//! Rendering a stereo frame takes tens of milliseconds, so the live simulator runs far below
//! the camera's 115 fps; it is for exercising the daemon end to end without a camera (the
//! truth of each frame travels with it, so errors can be watched live).

use super::{FrameSlot, Next, Source, SourceError, SourceInfo, host_now_ns, sleep_until};
use crate::recording::RecordingHeader;
use crate::sim::{Pose, Scenario, ScenarioParams, Scratch, SimConfig, Simulator, scenario};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// The simulator, rendering one scenario cycle over and over.
pub struct SimSource {
    simulator: Simulator,
    poses: Vec<Pose>,
    scratch: Scratch,
    info: SourceInfo,
    period: Duration,
    next_at: Option<Instant>,
    index: u64,
    limit: Option<u64>,
}

impl SimSource {
    /// A simulator of `config` walking `scenario` (`params.frames` poses per cycle) at `fps`
    /// frames per second, stopping after `limit` frames if given.
    ///
    /// # Errors
    /// [`SourceError::Open`] naming a bad parameter.
    pub fn new(
        config: SimConfig,
        scenario_kind: Scenario,
        params: ScenarioParams,
        fps: f64,
        limit: Option<u64>,
    ) -> Result<Self, SourceError> {
        if !(fps.is_finite() && fps > 0.0 && fps <= 1000.0) {
            return Err(SourceError::Open(format!(
                "sim rate {fps} fps: must be above 0 and at most 1000"
            )));
        }
        let bad = |e: crate::sim::SimError| SourceError::Open(format!("simulator: {e}"));
        params.validate(&config.geometry).map_err(bad)?;
        let simulator = Simulator::new(config.clone()).map_err(bad)?;
        let poses = scenario::poses(scenario_kind, &params, &config.geometry);
        for p in &poses {
            simulator.check_pose(p).map_err(bad)?;
        }
        let mut device = simulator.device().clone();
        device.fps = fps;
        let provenance = BTreeMap::from([
            ("program".to_string(), "inflink sim (live)".to_string()),
            (
                "light".to_string(),
                format!("{:?}", config.light).to_lowercase(),
            ),
            ("seed".to_string(), config.seed.to_string()),
        ]);
        let info = SourceInfo {
            kind: "sim",
            // As the spec is written, rate included.
            path: format!("sim:{}@{fps}", format!("{scenario_kind:?}").to_lowercase()),
            header: RecordingHeader {
                device,
                calibration: Some(simulator.calibration().clone()),
                geometry: Some(config.geometry.clone()),
                provenance,
            },
            paced: true,
        };
        Ok(Self {
            simulator,
            poses,
            scratch: Scratch::default(),
            info,
            period: Duration::from_secs_f64(1.0 / fps),
            next_at: None,
            index: 0,
            limit,
        })
    }
}

impl Source for SimSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_frame(&mut self, slot: &mut FrameSlot) -> Result<Next, SourceError> {
        if self.limit.is_some_and(|l| self.index >= l) || self.poses.is_empty() {
            return Ok(Next::End);
        }
        let at = *self.next_at.get_or_insert_with(Instant::now);
        sleep_until(at);
        // A late frame does not make the next ones early: the schedule restarts from now.
        self.next_at = Some((at + self.period).max(Instant::now()));
        let pose = &self.poses[(self.index % self.poses.len() as u64) as usize];
        let (frame, mut truth) = self.simulator.render(self.index, pose, &mut self.scratch);
        let now = host_now_ns();
        slot.seq = self.index;
        slot.host_ns = now;
        slot.device_ns = now.saturating_sub(1_500_000);
        truth.seq = self.index;
        truth.t_ns = now;
        slot.truth = Some(Box::new(truth));
        slot.fill(&frame.bytes)?;
        self.index += 1;
        Ok(Next::Frame)
    }
}
