//! Motion scenarios: the sequence of poses a simulated recording walks through.

use super::{ContactSpec, MAX_DEFLECTION_FRACTION, Pose, SimError, check_range};
use crate::geometry::LinkGeometry;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{PI, TAU};

/// A named motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Scenario {
    /// The straight link, untouched (only the noise changes).
    Rest,
    /// Bending in one direction, sweeping the tip from rest to the maximum and back.
    Bend,
    /// Bending in many directions: the bending plane turns while the deflection varies.
    Multi,
    /// A slightly bent link with contacts coming and going at varying places and depths.
    Contact,
    /// Every frame independent: random deflection, direction, twist, and a contact half the time.
    Random,
}

/// Limits and knobs of a scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScenarioParams {
    /// Number of frames.
    pub frames: usize,
    /// Largest tip deflection, metres.
    pub max_deflection: f64,
    /// Bending direction for `bend`, radians.
    pub direction: f64,
    /// Deepest contact, metres.
    pub max_depth: f64,
    /// Largest cap twist, radians.
    pub max_twist: f64,
    /// Seed of the random choices.
    pub seed: u64,
}

impl Default for ScenarioParams {
    fn default() -> Self {
        Self {
            frames: 60,
            max_deflection: 0.06,
            direction: 0.0,
            max_depth: 0.02,
            max_twist: 0.2,
            seed: 0,
        }
    }
}

impl ScenarioParams {
    /// Checks the limits against the link.
    ///
    /// # Errors
    /// A [`SimError`] naming the bad parameter and its allowed range.
    pub fn validate(&self, g: &LinkGeometry) -> Result<(), SimError> {
        check_range("--frames", self.frames as f64, 1.0, 1_000_000.0, "frames")?;
        check_range(
            "--max-deflection",
            self.max_deflection,
            0.0,
            MAX_DEFLECTION_FRACTION * g.length,
            "m (half the link length)",
        )?;
        check_range("--direction", self.direction, -TAU, TAU, "rad")?;
        check_range(
            "--max-depth",
            self.max_depth,
            0.0,
            0.4 * g.radius,
            "m (0.4 of the radius)",
        )?;
        check_range("--max-twist", self.max_twist, 0.0, PI, "rad")?;
        Ok(())
    }
}

/// Where contacts may be placed: clear of the base and of the cap.
fn contact_span(g: &LinkGeometry) -> (f64, f64) {
    let first = g.rings.first().map_or(0.02, |r| r.station());
    (first.max(0.02), g.length - 0.03)
}

/// The poses of `scenario`, one per frame.
pub fn poses(scenario: Scenario, p: &ScenarioParams, g: &LinkGeometry) -> Vec<Pose> {
    let n = p.frames;
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed ^ 0x5CE7_A210);
    let phase = |k: usize| {
        if n > 1 {
            k as f64 / (n - 1) as f64
        } else {
            0.0
        }
    };
    let (s_lo, s_hi) = contact_span(g);
    match scenario {
        Scenario::Rest => vec![Pose::REST; n],
        Scenario::Bend => (0..n)
            .map(|k| Pose {
                tip_deflection: p.max_deflection * 0.5 * (1.0 - (TAU * phase(k)).cos()),
                direction: p.direction,
                ..Pose::REST
            })
            .collect(),
        Scenario::Multi => {
            let turn = rng.random_range(0.0..TAU);
            (0..n)
                .map(|k| {
                    let t = phase(k);
                    Pose {
                        tip_deflection: p.max_deflection
                            * (0.3 + 0.7 * (0.5 - 0.5 * (2.0 * TAU * t).cos())),
                        direction: (turn + TAU * t).rem_euclid(TAU),
                        twist: p.max_twist * 0.5 * (TAU * t).sin(),
                        contact: None,
                    }
                })
                .collect()
        }
        Scenario::Contact => {
            let mut out = Vec::with_capacity(n);
            let bend_dir = rng.random_range(0.0..TAU);
            let mut k = 0;
            while k < n {
                // A gap without contact, then a press that ramps in and out.
                let gap = rng.random_range(3..8);
                let press = rng.random_range(8..16);
                let s = rng.random_range(s_lo..s_hi);
                let dir = rng.random_range(0.0..TAU);
                let depth = p.max_depth * rng.random_range(0.4..1.0);
                for j in 0..gap + press {
                    if k >= n {
                        break;
                    }
                    let bend = 0.1 * p.max_deflection * (0.5 - 0.5 * (TAU * phase(k)).cos());
                    let contact = (j >= gap).then(|| {
                        let f = (j - gap + 1) as f64 / (press + 1) as f64;
                        ContactSpec {
                            s,
                            direction: dir,
                            depth: depth * (PI * f).sin(),
                        }
                    });
                    out.push(Pose {
                        tip_deflection: bend,
                        direction: bend_dir,
                        twist: 0.0,
                        contact,
                    });
                    k += 1;
                }
            }
            out
        }
        Scenario::Random => (0..n)
            .map(|_| {
                let contact = rng.random_bool(0.5).then(|| ContactSpec {
                    s: rng.random_range(s_lo..s_hi),
                    direction: rng.random_range(0.0..TAU),
                    depth: p.max_depth * rng.random_range(0.1..1.0),
                });
                Pose {
                    tip_deflection: rng.random_range(0.0..=p.max_deflection),
                    direction: rng.random_range(0.0..TAU),
                    twist: if p.max_twist > 0.0 {
                        rng.random_range(-p.max_twist..=p.max_twist)
                    } else {
                        0.0
                    },
                    contact,
                }
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bend_sweeps_to_the_maximum_and_back() {
        let g = LinkGeometry::default();
        let p = ScenarioParams {
            frames: 41,
            ..Default::default()
        };
        let poses = poses(Scenario::Bend, &p, &g);
        assert_eq!(poses[0].tip_deflection, 0.0);
        assert!((poses[20].tip_deflection - 0.06).abs() < 1e-12);
        assert!(poses[40].tip_deflection < 1e-12);
    }

    #[test]
    fn contact_scenario_has_contacts_coming_and_going() {
        let g = LinkGeometry::default();
        let p = ScenarioParams {
            frames: 60,
            seed: 3,
            ..Default::default()
        };
        let poses = poses(Scenario::Contact, &p, &g);
        let on = poses.iter().filter(|q| q.contact.is_some()).count();
        assert!(on > 10 && on < 55, "{on}");
        assert!(
            poses
                .iter()
                .all(|q| q.contact.is_none_or(|c| c.depth <= 0.02 && c.s > 0.009))
        );
    }

    #[test]
    fn same_seed_same_poses_other_seed_other_poses() {
        let g = LinkGeometry::default();
        let p = ScenarioParams {
            seed: 9,
            ..Default::default()
        };
        assert_eq!(
            poses(Scenario::Random, &p, &g),
            poses(Scenario::Random, &p, &g)
        );
        let q = ScenarioParams { seed: 10, ..p };
        assert_ne!(
            poses(Scenario::Random, &p, &g),
            poses(Scenario::Random, &q, &g)
        );
    }

    #[test]
    fn limits_are_checked() {
        let g = LinkGeometry::default();
        let p = ScenarioParams {
            max_depth: -0.001,
            ..Default::default()
        };
        assert_eq!(p.validate(&g).unwrap_err().name, "--max-depth");
        let p = ScenarioParams {
            max_deflection: 0.5,
            ..Default::default()
        };
        assert_eq!(p.validate(&g).unwrap_err().name, "--max-deflection");
    }
}
