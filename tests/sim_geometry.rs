//! The simulator's images against geometry computed independently from the calibration and
//! the ground truth: ring edges, eye symmetry, cap markers, bending and contact.

use crate::util::{self, Plane};
use inflink::camera::EyeCalibration;
use inflink::recording::Truth;
use inflink::recording::truth::Visibility;
use inflink::sim::{CameraKind, ContactSpec, Pose, Scratch, SimConfig, Simulator};
use nalgebra::{Rotation3, Vector3};
use std::f64::consts::{FRAC_PI_2, PI, TAU};

fn clean(camera: CameraKind) -> Simulator {
    Simulator::new(SimConfig {
        camera,
        noise: 0.0,
        blur: 0.0,
        ..SimConfig::default()
    })
    .unwrap()
}

/// Renders `pose` and returns each eye's image (the green channel for RGB) and the truth.
fn render(sim: &Simulator, pose: &Pose) -> (Vec<Plane>, Truth) {
    let (frame, truth) = sim.render(0, pose, &mut Scratch::default());
    let d = sim.device();
    let (w, h) = (d.width as usize, d.height as usize);
    let planes = match sim.config().camera {
        CameraKind::Stereo => (0..2)
            .map(|e| Plane::from_interleaved(&frame.bytes, w, h, 2, e))
            .collect(),
        CameraKind::Mono => vec![Plane::from_interleaved(&frame.bytes, w, h, 3, 1)],
    };
    (planes, truth)
}

/// Light and dark paint levels, read off the image itself.
fn levels(img: &Plane) -> (f64, f64) {
    let mut v = img.px.clone();
    v.sort_by(f64::total_cmp);
    (v[v.len() * 95 / 100], v[v.len() * 5 / 100])
}

/// The cross-section frame at arc length `s` from the truth's centreline samples: position by
/// linear interpolation, orientation as the minimal rotation taking +z to the tangent.
fn section(truth: &Truth, s: f64) -> (Vector3<f64>, Rotation3<f64>) {
    let c = &truth.centreline;
    let k = c
        .iter()
        .position(|p| p.s >= s)
        .unwrap_or(c.len() - 1)
        .max(1);
    let (a, b) = (&c[k - 1], &c[k]);
    let f = (s - a.s) / (b.s - a.s);
    let pa = Vector3::new(a.x, a.y, a.z);
    let pb = Vector3::new(b.x, b.y, b.z);
    let t = (pb - pa).normalize();
    let rot = Rotation3::rotation_between(&Vector3::z(), &t).unwrap_or_else(Rotation3::identity);
    (pa + f * (pb - pa), rot)
}

/// Checks the ring edges of every ring that `eye_index` fully sees against the projection of
/// the truth geometry; returns (points checked, worst error in pixels).
fn check_ring_edges(sim: &Simulator, pose: &Pose) -> (usize, f64) {
    let (planes, truth) = render(sim, pose);
    let g = &sim.config().geometry;
    let mut checked = 0;
    let mut worst: f64 = 0.0;
    for (e, (img, eye)) in planes.iter().zip(&sim.calibration().eyes).enumerate() {
        let (light, dark) = levels(img);
        let mid = 0.5 * (light + dark);
        for (ring, vis) in g.rings.iter().zip(&truth.visibility[e].rings) {
            let point = |s: f64, phi: f64| {
                let (c, rot) = section(&truth, s);
                let p = c + rot * Vector3::new(g.radius * phi.cos(), g.radius * phi.sin(), 0.0);
                util::project(eye, [p.x, p.y, p.z])
            };
            for k in 0..72 {
                let phi = TAU * k as f64 / 72.0;
                let (Some(a), Some(b), Some(m)) = (
                    point(ring.start, phi),
                    point(ring.end, phi),
                    point(ring.station(), phi),
                ) else {
                    continue;
                };
                let inside = |p: (f64, f64)| {
                    p.0 > 3.0
                        && p.1 > 3.0
                        && p.0 < eye.width as f64 - 4.0
                        && p.1 < eye.height as f64 - 4.0
                };
                // The wall simply ends at the base, so a ring starting there has no painted near
                // edge. Rings cut by the image border (ring 1 in the stereo eyes) are checked
                // where their edges are in view; occluded rings are not checked.
                let edges: &[(f64, f64)] = if ring.start > 0.0 { &[a, b] } else { &[b] };
                if *vis == Visibility::Hidden || !edges.iter().all(|&p| inside(p)) {
                    continue;
                }
                if *vis == Visibility::Partial && pose.tip_deflection > 0.0 {
                    continue;
                }
                // Measure across the ring: along the line from one predicted edge to the other.
                let (du, dv) = (a.0 - b.0, a.1 - b.1);
                let width = du.hypot(dv);
                let dir = (du / width, dv / width);
                if width >= 3.0 {
                    for &p in edges {
                        let off = util::crossing(img, p, dir, 1.2, mid).unwrap_or_else(|| {
                            panic!("ring {} edge not found near {p:?} in eye {e}", ring.index)
                        });
                        worst = worst.max(off.abs());
                        checked += 1;
                    }
                } else {
                    // Too thin for two edges: its darkness centre must sit on the ring's centre.
                    let reach = 0.5 * width + 0.5;
                    let (mut sum, mut mass) = (0.0, 0.0);
                    let n = 60;
                    for j in -n..=n {
                        let t = reach * j as f64 / n as f64;
                        if let Some(v) = img.sample(m.0 + t * dir.0, m.1 + t * dir.1) {
                            let d = ((light - v) / (light - dark)).clamp(0.0, 1.0);
                            sum += d * t;
                            mass += d;
                        }
                    }
                    assert!(mass > 0.0, "ring {} invisible near {m:?}", ring.index);
                    worst = worst.max((sum / mass).abs());
                    checked += 1;
                }
            }
        }
    }
    (checked, worst)
}

#[test]
fn rest_ring_edges_match_the_projection_formula_mono() {
    let (checked, worst) = check_ring_edges(&clean(CameraKind::Mono), &Pose::REST);
    assert!(checked > 1000, "{checked}");
    assert!(worst < 0.5, "worst edge error {worst} px");
}

#[test]
fn rest_ring_edges_match_the_projection_formula_stereo() {
    let (checked, worst) = check_ring_edges(&clean(CameraKind::Stereo), &Pose::REST);
    assert!(checked > 1500, "{checked}");
    assert!(worst < 0.5, "worst edge error {worst} px");
}

#[test]
fn mono_rest_rings_are_circles_of_radius_f_r_over_z() {
    let sim = clean(CameraKind::Mono);
    let (planes, _) = render(&sim, &Pose::REST);
    let img = &planes[0];
    let eye = &sim.calibration().eyes[0];
    let (light, dark) = levels(img);
    let g = &sim.config().geometry;
    for ring in &g.rings[1..8] {
        for z in [ring.start, ring.end] {
            let want = eye.fx * g.radius / z;
            if want > 230.0 {
                continue;
            }
            // Mean measured radius over many directions: the circle's radius.
            let mut radii = Vec::new();
            for k in 0..90 {
                let b = TAU * k as f64 / 90.0;
                let dir = (b.cos(), b.sin());
                let p = (eye.cx + want * dir.0, eye.cy + want * dir.1);
                if let Some(off) = util::crossing(img, p, dir, 1.5, 0.5 * (light + dark)) {
                    radii.push(want + off);
                }
            }
            assert!(radii.len() > 80);
            let mean = radii.iter().sum::<f64>() / radii.len() as f64;
            assert!(
                (mean - want).abs() < 0.5,
                "ring {} z {z}: radius {mean} vs {want}",
                ring.index
            );
        }
    }
}

#[test]
fn left_and_right_eyes_mirror_each_other_at_rest() {
    let sim = clean(CameraKind::Stereo);
    let (planes, _) = render(&sim, &Pose::REST);
    let (l, r) = (&planes[0], &planes[1]);
    let (w, h) = (l.w, l.h);
    let mut total = 0.0;
    let mut worst: f64 = 0.0;
    for y in 0..h {
        for x in 0..w {
            // The last six left-eye pixels carry the embedded line, not image.
            if y == h - 1 && x >= w - 6 {
                continue;
            }
            let d = (l.px[y * w + x] - r.px[y * w + (w - 1 - x)]).abs();
            total += d;
            worst = worst.max(d);
        }
    }
    let mean = total / (w * h) as f64;
    assert!(mean < 0.05 && worst <= 2.0, "mean {mean}, worst {worst}");
    // And they are not simply identical: the eyes are 40 mm apart.
    let same: f64 =
        l.px.iter()
            .zip(&r.px)
            .map(|(a, b)| (a - b).abs())
            .sum::<f64>()
            / (w * h) as f64;
    assert!(same > 5.0, "{same}");
}

fn marker_positions(sim: &Simulator, twist: f64, eye: &EyeCalibration) -> Vec<(f64, f64)> {
    let g = &sim.config().geometry;
    g.marker_centres()
        .iter()
        .map(|&(a, _)| {
            let (s, c) = twist.sin_cos();
            util::project(eye, [a * c, a * s, g.length]).unwrap()
        })
        .collect()
}

#[test]
fn cap_markers_land_where_the_calibration_predicts() {
    for camera in [CameraKind::Stereo, CameraKind::Mono] {
        let sim = clean(camera);
        for twist in [0.0, 0.4] {
            let (planes, truth) = render(
                &sim,
                &Pose {
                    twist,
                    ..Pose::REST
                },
            );
            assert_eq!(truth.tip.rotation, twist);
            for (img, eye) in planes.iter().zip(&sim.calibration().eyes) {
                let (light, dark) = levels(img);
                for (u, v) in marker_positions(&sim, twist, eye) {
                    let (hu, hv) = (5, if eye.fy < eye.fx { 3 } else { 5 });
                    let (cu, cv) = (u.round() as usize, v.round() as usize);
                    let (mu, mv) =
                        util::dark_centroid(img, cu - hu, cu + hu, cv - hv, cv + hv, light, dark);
                    assert!(
                        (mu - u).abs() < 0.3 && (mv - v).abs() < 0.3,
                        "{camera:?} {} twist {twist}: marker at ({mu:.2}, {mv:.2}), predicted ({u:.2}, {v:.2})",
                        eye.name
                    );
                }
            }
        }
    }
}

#[test]
fn bent_rings_sit_where_the_truth_centreline_puts_them() {
    let sim = clean(CameraKind::Stereo);
    for (deflection, direction) in [(0.03, FRAC_PI_2), (0.05, 2.5), (0.06, 0.0)] {
        let pose = Pose {
            tip_deflection: deflection,
            direction,
            ..Pose::REST
        };
        let (checked, worst) = check_ring_edges(&sim, &pose);
        assert!(checked > 800, "{checked}");
        assert!(
            worst < 0.5,
            "bend {deflection} m at {direction} rad: worst edge error {worst} px"
        );
    }
}

#[test]
fn bending_moves_the_image_of_the_tip_the_way_the_truth_says() {
    let sim = clean(CameraKind::Stereo);
    let (rest, _) = render(&sim, &Pose::REST);
    // Bend up (+y): the far rings and the cap move up in the image (smaller v) in both eyes.
    let (bent, truth) = render(
        &sim,
        &Pose {
            tip_deflection: 0.04,
            direction: FRAC_PI_2,
            ..Pose::REST
        },
    );
    assert!(truth.tip.y > 0.039 && truth.tip.x.abs() < 1e-12);
    assert!(
        truth.deflection.windows(2).all(|w| w[1].y > w[0].y),
        "deflection grows along the link"
    );
    for (e, eye) in sim.calibration().eyes.iter().enumerate() {
        let (light, dark) = levels(&rest[e]);
        let centroid = |img: &Plane, p: (f64, f64)| {
            let (cu, cv) = (p.0.round() as usize, p.1.round() as usize);
            util::dark_centroid(img, cu - 30, cu + 30, cv - 14, cv + 14, light, dark)
        };
        let tip = util::project(eye, [truth.tip.x, truth.tip.y, truth.tip.z]).unwrap();
        let at_rest = util::project(eye, [0.0, 0.0, 0.456]).unwrap();
        let (_, v_rest) = centroid(&rest[e], at_rest);
        let (_, v_bent) = centroid(&bent[e], tip);
        assert!(v_bent < v_rest - 5.0, "eye {e}: {v_bent} vs {v_rest}");
    }
}

/// Where on the undeformed wall the ray through pixel `(u, v)` of a fisheye eye lands: the
/// arc length and azimuth, from the inverse equidistant formula and a ray-cylinder solve.
fn rest_wall_hit(eye: &EyeCalibration, radius: f64, u: f64, v: f64) -> (f64, f64) {
    let (du, dv) = ((u - eye.cx) / eye.fx, (v - eye.cy) / eye.fy);
    let theta = du.hypot(dv);
    let (st, ct) = theta.sin_cos();
    // Camera axes to link axes: y flips.
    let d = [st * du / theta, -st * dv / theta, ct];
    let ex = eye.position[0];
    let a = d[0] * d[0] + d[1] * d[1];
    let b = 2.0 * ex * d[0];
    let c = ex * ex - radius * radius;
    let t = (-b + (b * b - 4.0 * a * c).sqrt()) / (2.0 * a);
    (t * d[2], (t * d[1]).atan2(ex + t * d[0]))
}

#[test]
fn a_contact_dents_exactly_the_ring_it_should() {
    let sim = clean(CameraKind::Stereo);
    let g = sim.config().geometry.clone();
    let (rest, _) = render(&sim, &Pose::REST);
    for ring in [3usize, 6, 9] {
        let s = g.rings[ring - 1].station();
        for direction in [FRAC_PI_2, 3.6] {
            let pose = Pose {
                contact: Some(ContactSpec {
                    s,
                    direction,
                    depth: 0.015,
                }),
                ..Pose::REST
            };
            let (dented, truth) = render(&sim, &pose);
            assert_eq!(truth.contact.ring, Some(ring));
            let eye = &sim.calibration().eyes[0];
            let (w, h) = (rest[0].w, rest[0].h);
            // Changed pixels, binned by the ring neighbourhood (station +- half a pitch) that
            // the pixel showed at rest.
            let mut per_ring = vec![0usize; g.rings.len() + 1];
            let (mut changed, mut on_side) = (0, 0);
            for y in 0..h {
                for x in 0..w {
                    if (rest[0].px[y * w + x] - dented[0].px[y * w + x]).abs() < 40.0 {
                        continue;
                    }
                    changed += 1;
                    let (hs, azimuth) = rest_wall_hit(eye, g.radius, x as f64, y as f64);
                    let bin = g
                        .rings
                        .iter()
                        .position(|r| (hs - r.station()).abs() <= 0.5 * g.ring_pitch);
                    per_ring[bin.unwrap_or(g.rings.len())] += 1;
                    let mut da = (azimuth - direction).rem_euclid(TAU);
                    if da > PI {
                        da = TAU - da;
                    }
                    if da < 1.0 {
                        on_side += 1;
                    }
                }
            }
            assert!(changed > 20, "ring {ring}: only {changed} pixels changed");
            let most = per_ring
                .iter()
                .enumerate()
                .max_by_key(|(_, n)| **n)
                .unwrap()
                .0
                + 1;
            assert_eq!(most, ring, "changes per ring neighbourhood: {per_ring:?}");
            // Nothing nearer the base than the dented ring changes (but for pixels straddling
            // its near edge: far out, one pixel spans a centimetre of wall); the dented ring
            // changes most. (The dented wall moves inward, so it also hides wall beyond it.)
            let nearer: usize = per_ring[..ring - 1].iter().sum();
            assert!(
                (nearer as f64) <= 0.05 * changed as f64 && per_ring[ring - 1] > 20,
                "ring {ring} dir {direction}: changes per ring neighbourhood {per_ring:?}"
            );
            let side = on_side as f64 / changed as f64;
            assert!(
                side > 0.9,
                "ring {ring} dir {direction}: {side:.2} on the contact side"
            );
        }
    }
}

#[test]
fn visibility_reports_the_partial_first_ring_and_hidden_far_rings() {
    let sim = clean(CameraKind::Stereo);
    let (_, rest) = render(&sim, &Pose::REST);
    let g = sim.config().geometry.clone();
    for (eye, cal) in rest.visibility.iter().zip(&sim.calibration().eyes) {
        assert_eq!(
            eye.rings[0],
            Visibility::Partial,
            "{}: ring 1 is cut by the border",
            eye.eye
        );
        assert!(eye.markers.iter().all(|v| *v == Visibility::Visible));
        assert!(
            eye.rings.iter().all(|v| *v != Visibility::Hidden),
            "{:?}",
            eye.rings
        );
        // Rings count as visible while they and the gaps beside them are at least 2 px wide in
        // the image; far out the spacing shrinks below that. Check the cut-over independently:
        // the narrowest spacing over the ring's outline, from the projection formula.
        let spacing = |i: usize| {
            let r = &g.rings[i];
            let before = if i > 0 { g.rings[i - 1].end } else { 0.0 };
            let after = g.rings.get(i + 1).map_or(g.length, |n| n.start);
            (0..90)
                .map(|k| {
                    let phi = TAU * k as f64 / 90.0;
                    let p = |z: f64| {
                        util::project(cal, [g.radius * phi.cos(), g.radius * phi.sin(), z])
                    };
                    let pts = [before, r.start, r.end, after].map(p);
                    pts.windows(2)
                        .enumerate()
                        .filter(|(j, _)| i > 0 || *j > 0)
                        .filter_map(|(_, w)| Some((w[0]?.0 - w[1]?.0).hypot(w[0]?.1 - w[1]?.1)))
                        .fold(f64::INFINITY, f64::min)
                })
                .fold(f64::INFINITY, f64::min)
        };
        for i in 1..g.rings.len() {
            let want = if spacing(i) >= 2.0 {
                Visibility::Visible
            } else {
                Visibility::Partial
            };
            assert_eq!(
                eye.rings[i],
                want,
                "{} ring {}: spacing {:.2} px",
                eye.eye,
                i + 1,
                spacing(i)
            );
        }
        assert_eq!(eye.rings[1], Visibility::Visible);
    }
    // A strong bend hides the far rings behind the near wall on the inside of the bend.
    let (_, bent) = render(
        &sim,
        &Pose {
            tip_deflection: 0.2,
            direction: 0.0,
            ..Pose::REST
        },
    );
    assert!(
        bent.visibility
            .iter()
            .any(|e| e.rings.iter().any(|v| *v != Visibility::Visible))
    );
}

#[test]
fn stereo_frames_carry_the_lm010_embedded_line() {
    let sim = clean(CameraKind::Stereo);
    let mut scratch = Scratch::default();
    for k in [0u64, 5, 130] {
        let (frame, _) = sim.render(k, &Pose::REST, &mut scratch);
        // The LeapUVC manual's decoding, written out: left-eye bytes of the last 6 pixels.
        let b = &frame.bytes[frame.bytes.len() - 12..];
        let label1 = (b[6] >> 4) & 1;
        let label2 = ((b[2] & 0xF) << 4) + (b[4] & 0xF);
        let label = label1.max(label2) & 0x7F;
        let exposure = ((b[6] as u32 & 0xF) << 5) + (b[8] as u32 & 0x1F);
        assert_eq!(label as u64, k & 0x7F);
        assert_eq!(exposure, 400);
        assert_eq!(b[10] & 0x1F, 16);
    }
}
