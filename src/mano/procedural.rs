//! The bundled MANO-compatible right hand, built in code at run time (no
//! binary blob, no licensed data) and the same on every call.
//!
//! **Frame** (MANO's canonical right hand, as far as we know it): metres;
//! fingers point along −x, the palm faces −y (the back of the hand is +y),
//! the thumb is on the +z side. The template is not wrist-centred: the wrist
//! joint sits near (0.095, 0.003, 0.005), the middle knuckle near the origin,
//! as in the official model, so translations carry over between the two.
//! Zero pose is the flat hand; finger flexion is a positive rotation about
//! (roughly) +z, i.e. about `finger direction × (−y)`.
//!
//! **Mesh.** MANO's topology is a sphere with one hole (the wrist opening):
//! with 778 vertices and a 16-edge opening, Euler's formula leaves exactly
//! 1538 triangles (F = 2V − 2 − 16), so we build that: every edge is shared
//! by exactly two triangles with opposite orientation, except the 16 edges
//! around the wrist. Pieces, each a ring-and-strip surface:
//! - the wrist opening (ring of 16) and a wrist ring of 28, joined to the
//!   palm by zipper strips;
//! - the palm: 6 rings of 44 points from the wrist to the knuckles, each ring
//!   the border of a 17 × 5 grid (17 quads across the width, 5 through the
//!   thickness), 3 interior points cut out for the thumb's root;
//! - the knuckle end: that 17 × 5 grid with a 3 × 3 hole per finger, every
//!   remaining cell a quad joining the last palm ring to the finger roots
//!   (margins, and the one-cell webs between fingers);
//! - four fingers: a root ring of 12 (the hole's border), 7 rings of 12 along
//!   the phalanges (one at each of the two inner joints) and a fingertip
//!   apex — the fingertip vertex itself;
//! - the thumb: the same tube on the 12-point border of a 4 × 2 hole on the
//!   palm's radial-palmar side.
//!
//! Vertex counts: 16 + 28 + 6·44 − 3 (wrist and palm) + 4·(12 + 7·12 + 1)
//! (fingers) + (7·12 + 1) (thumb) = 778. Vertices are numbered palm first,
//! then index, middle, ring, pinky, thumb, with the five fingertip apexes
//! placed at MANO's fingertip ids (`MANO_FINGERTIPS`), so `keypoints21` works
//! unchanged.
//!
//! **Model.** Joints are designed (adult hand: palm ~9.4 cm from wrist to
//! middle knuckle, ~8.4 cm wide, fingers 6.3–8.3 cm); `J_regressor`
//! reproduces each one from nearby vertices (non-negative rows summing to 1).
//! Skinning weights blend parent and child with smoothsteps centred on each
//! joint along the bone chain. Ten shape blend shapes (size, finger length,
//! palm width, palm length, finger thickness, thumb length, palm thickness,
//! index-vs-ring length, pinky length, finger taper), orthogonalised in that
//! order. Pose correctives: near each joint, linear in that joint's (R − I),
//! restoring the radius LBS loses in the blend zone and lifting the knuckle.

use glam::DVec3;

use crate::mano::asset::{ManoAsset, NUM_FACES};
use crate::ops::lbs::{
    ManoArrays, MANO_FINGERTIPS, MANO_PARENTS, NUM_BETAS, NUM_JOINTS, NUM_POSE_FEATURES, NUM_VERTS,
};

const DORSAL: DVec3 = DVec3::new(0.0, 1.0, 0.0);
const WRIST: usize = 0;
/// Design position of the wrist joint.
const WRIST_JOINT: DVec3 = DVec3::new(0.0955, 0.003, 0.005);

/// Palm grid: quads across the width (radial → ulnar) and through the
/// thickness (palmar → dorsal).
const PALM_COLS: i64 = 17;
const PALM_ROWS: i64 = 5;
/// Points around each palm ring: the border of the grid.
const PALM_RING: usize = (2 * (PALM_COLS + PALM_ROWS)) as usize;
/// Palm rings, wrist side to knuckles.
const PALM_STATIONS: usize = 6;
/// Points around each finger and thumb ring.
const TUBE_RING: usize = 12;
/// Rings of each finger or thumb beyond its root.
const TUBE_RINGS: usize = 7;
const WRIST_OPENING: usize = 16;
const WRIST_RING: usize = 28;
/// The thumb's root: a block of palm quads, 4 around the ring from
/// `THUMB_FIRST_POINT`, between stations 0 and 2.
const THUMB_FIRST_POINT: i64 = 42;
const THUMB_AROUND: i64 = 4;
const THUMB_ALONG: i64 = 2;

/// A finger or the thumb: three joints and the tip end, with the
/// cross-section along it.
#[derive(Clone, Copy, Debug)]
struct Chain {
    /// MANO index of the first joint (MCP or thumb CMC); the next two follow.
    first_joint: usize,
    /// The three joints, then the end of the tip.
    points: [DVec3; 4],
    /// Half-width of the cross-section at the first joint and near the tip.
    radius: [f64; 2],
    /// Half-thickness / half-width.
    flatness: f64,
    /// Reference for the cross-section's dorsal (nail-side) direction.
    up: DVec3,
    /// Half-widths of the skinning blends at the three joints.
    blend: [f64; 3],
    /// Where along the chain the parent → first joint blend is centred.
    root_blend_at: f64,
    /// Position of the first ring beyond the root, as a fraction of the
    /// first segment.
    first_ring: f64,
}

impl Chain {
    /// A chain from its first joint, segment lengths, and segment headings:
    /// (angle from −x toward +z in the palm plane, then −y droop per unit).
    fn new(
        first_joint: usize,
        base: DVec3,
        lengths: [f64; 3],
        headings: [(f64, f64); 3],
        radius: [f64; 2],
    ) -> Chain {
        let mut points = [base; 4];
        for k in 0..3 {
            let (angle, droop) = headings[k];
            let a = angle.to_radians();
            let dir = DVec3::new(-a.cos(), -droop, a.sin()).normalize();
            points[k + 1] = points[k] + dir * lengths[k];
        }
        Chain {
            first_joint,
            points,
            radius,
            flatness: 0.88,
            up: DORSAL,
            blend: [0.010, 0.007, 0.006],
            root_blend_at: 0.0,
            first_ring: 0.45,
        }
    }

    fn dir(&self, k: usize) -> DVec3 {
        (self.points[k + 1] - self.points[k]).normalize()
    }

    /// Arc length at the three joints and the tip end.
    fn stations(&self) -> [f64; 4] {
        let mut s = [0.0; 4];
        for k in 0..3 {
            s[k + 1] = s[k] + (self.points[k + 1] - self.points[k]).length();
        }
        s
    }

    fn segment(&self, s: f64) -> usize {
        let st = self.stations();
        if s < st[1] {
            0
        } else if s < st[2] {
            1
        } else {
            2
        }
    }

    /// The point at arc length `s` on the bone polyline.
    fn point(&self, s: f64) -> DVec3 {
        let k = self.segment(s);
        self.points[k] + self.dir(k) * (s - self.stations()[k])
    }

    /// The direction at `s`, turning smoothly within 4 mm of the inner joints.
    fn tangent(&self, s: f64) -> DVec3 {
        let st = self.stations();
        for (k, &station) in st.iter().enumerate().take(3).skip(1) {
            let u = (s - station) / 0.004;
            if u.abs() < 1.0 {
                return self.dir(k - 1).lerp(self.dir(k), smooth(u)).normalize();
            }
        }
        self.dir(self.segment(s))
    }

    /// (tangent, side, dorsal) at `s`; side = dorsal × tangent points to the
    /// radial (+z) side of a finger.
    fn frame(&self, s: f64) -> (DVec3, DVec3, DVec3) {
        let t = self.tangent(s);
        let d = (self.up - t * self.up.dot(t)).normalize();
        (t, d.cross(t), d)
    }

    fn length(&self) -> f64 {
        self.stations()[3]
    }

    /// Half-width at `s`: tapering, slightly swollen at the inner joints,
    /// rounded into a dome over the last tip radius.
    fn half_width(&self, s: f64) -> f64 {
        let st = self.stations();
        let total = st[3];
        let tip = self.radius[1];
        let mut r = self.radius[0] + (tip - self.radius[0]) * (s / total).clamp(0.0, 1.0);
        for &joint in &st[1..3] {
            r *= 1.0 + 0.05 * (-((s - joint) / 0.004).powi(2)).exp();
        }
        let dome = total - tip;
        if s > dome {
            r *= (1.0 - ((s - dome) / tip).powi(2)).max(0.0).sqrt();
        }
        r
    }

    /// Arc lengths of the rings beyond the root: mid proximal phalanx, the
    /// second joint, mid middle phalanx, the third joint, the distal
    /// phalanx, and two dome rings before the apex.
    fn ring_stations(&self) -> [f64; TUBE_RINGS] {
        let st = self.stations();
        let dome = st[3] - self.radius[1];
        [
            self.first_ring * st[1],
            st[1],
            0.5 * (st[1] + st[2]),
            st[2],
            st[2] + 0.4 * (st[3] - st[2]),
            dome + 0.5 * self.radius[1],
            dome + 0.85 * self.radius[1],
        ]
    }

    /// A point of the ring at `s` at angle `theta` (0 = side, π/2 = dorsal);
    /// the palmar side is fuller along the distal phalanx (the pad).
    fn ring_point(&self, s: f64, theta: f64) -> DVec3 {
        let (_, e, d) = self.frame(s);
        let r = self.half_width(s);
        let st = self.stations();
        let (sin, cos) = theta.sin_cos();
        let pad = if sin < 0.0 {
            let mid = 0.5 * (st[2] + st[3]);
            1.0 + 0.12 * (-((s - mid) / 0.008).powi(2)).exp()
        } else {
            1.0
        };
        self.point(s) + e * (r * cos) + d * (r * self.flatness * pad * sin)
    }

    /// Share of the first joint (against the wrist) at `s`.
    fn root_share(&self, s: f64) -> f64 {
        smooth((s - self.root_blend_at) / self.blend[0])
    }

    /// Skinning weights of (parent, first, second, third joint) at `s`.
    fn weights(&self, s: f64) -> [f64; 4] {
        let st = self.stations();
        let a = self.root_share(s);
        let b = smooth((s - st[1]) / self.blend[1]);
        let c = smooth((s - st[2]) / self.blend[2]);
        [1.0 - a, a - b, b - c, c]
    }
}

/// Smoothstep from 0 at u = −1 to 1 at u = 1.
fn smooth(u: f64) -> f64 {
    let t = ((u + 1.0) * 0.5).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// The designed hand: fingers radial to ulnar (index, middle, ring, pinky),
/// then the thumb.
struct Design {
    fingers: [Chain; 4],
    thumb: Chain,
}

impl Design {
    fn new() -> Design {
        let finger = |first, base, lengths, heading: f64, radius| {
            Chain::new(
                first,
                base,
                lengths,
                [(heading, -0.04), (heading, 0.0), (heading, 0.02)],
                radius,
            )
        };
        let index = finger(
            1,
            DVec3::new(0.0080, 0.0020, 0.0255),
            [0.034, 0.022, 0.021],
            4.0,
            [0.0090, 0.0076],
        );
        let middle = finger(
            4,
            DVec3::new(0.0010, 0.0040, 0.0030),
            [0.036, 0.024, 0.023],
            -6.0,
            [0.0092, 0.0078],
        );
        let ring = finger(
            10,
            DVec3::new(0.0130, 0.0020, -0.0195),
            [0.033, 0.023, 0.022],
            -14.0,
            [0.0086, 0.0073],
        );
        let pinky = finger(
            7,
            DVec3::new(0.0270, -0.0020, -0.0370),
            [0.025, 0.018, 0.020],
            -26.0,
            [0.0076, 0.0064],
        );
        let mut thumb = Chain::new(
            13,
            DVec3::new(0.0710, -0.0090, 0.0310),
            [0.031, 0.028, 0.025],
            [(50.0, 0.05), (36.0, 0.15), (28.0, 0.15)],
            [0.0105, 0.0086],
        );
        // The thumb is turned about its axis: its nail faces the radial side.
        thumb.up = DVec3::new(0.0, 0.5, 0.87).normalize();
        thumb.flatness = 0.9;
        // The thenar follows the thumb's first joint: a long blend that
        // spans the strip from the thumb's root on the palm to its first ring.
        thumb.blend = [0.040, 0.008, 0.006];
        thumb.first_ring = 0.3;
        Design {
            fingers: [index, middle, ring, pinky],
            thumb,
        }
    }

    fn chains(&self) -> [&Chain; 5] {
        let f = &self.fingers;
        [&f[0], &f[1], &f[2], &f[3], &self.thumb]
    }

    /// The 16 joints in MANO order.
    fn joints(&self) -> [DVec3; NUM_JOINTS] {
        let mut j = [DVec3::ZERO; NUM_JOINTS];
        j[WRIST] = WRIST_JOINT;
        for chain in self.chains() {
            for k in 0..3 {
                j[chain.first_joint + k] = chain.points[k];
            }
        }
        j
    }
}

/// What a vertex is part of, for weights and blend shapes.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Part {
    Palm,
    /// A finger (0..4 radial to ulnar) or the thumb (4) tube vertex, at arc
    /// length `s` from its first joint, on the ring around `centre`.
    Tube {
        chain: usize,
        s: f64,
        centre: DVec3,
    },
}

#[derive(Default)]
struct Mesh {
    pos: Vec<DVec3>,
    part: Vec<Part>,
    faces: Vec<[usize; 3]>,
}

impl Mesh {
    fn vertex(&mut self, p: DVec3, part: Part) -> usize {
        self.pos.push(p);
        self.part.push(part);
        self.pos.len() - 1
    }

    /// Two triangles, split along the shorter diagonal (orientation is made
    /// consistent afterwards).
    fn quad(&mut self, a: usize, b: usize, c: usize, d: usize) {
        let p = &self.pos;
        if p[a].distance(p[c]) <= p[b].distance(p[d]) {
            self.faces.push([a, b, c]);
            self.faces.push([a, c, d]);
        } else {
            self.faces.push([a, b, d]);
            self.faces.push([b, c, d]);
        }
    }

    /// Quads between two rings of the same size, point m to point m.
    fn strip(&mut self, a: &[usize], b: &[usize]) {
        let n = a.len();
        for m in 0..n {
            self.quad(a[m], a[(m + 1) % n], b[(m + 1) % n], b[m]);
        }
    }

    /// Triangles between two rings of any sizes, both starting at the same
    /// angle and running the same way; `pa`/`pb` are each point's progress
    /// around its ring in [0, 1).
    fn zipper(&mut self, a: &[usize], pa: &[f64], b: &[usize], pb: &[f64]) {
        let (na, nb) = (a.len(), b.len());
        let next = |p: &[f64], i: usize| if i + 1 < p.len() { p[i + 1] } else { 1.0 };
        let (mut i, mut j) = (0, 0);
        while i < na || j < nb {
            let advance_a = j >= nb || (i < na && next(pa, i) <= next(pb, j));
            if advance_a {
                self.faces.push([a[i], a[(i + 1) % na], b[j % nb]]);
                i += 1;
            } else {
                self.faces.push([a[i % na], b[(j + 1) % nb], b[j]]);
                j += 1;
            }
        }
    }
}

/// The border points of a w × h block of grid cells with corner (c0, r0),
/// in order: along the bottom, up the right, back along the top, down the left.
fn rect_loop(c0: i64, r0: i64, w: i64, h: i64) -> Vec<(i64, i64)> {
    let mut out = Vec::new();
    out.extend((0..w).map(|i| (c0 + i, r0)));
    out.extend((0..h).map(|i| (c0 + w, r0 + i)));
    out.extend((0..w).map(|i| (c0 + w - i, r0 + h)));
    out.extend((0..h).map(|i| (c0, r0 + h - i)));
    out
}

/// Angles for a tube's rings: evenly spaced, starting at the first root
/// point's angle and turning the same way as the root loop does.
fn ring_angles(raw: &[f64]) -> Vec<f64> {
    let wrap = |a: f64| {
        (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
    };
    let turn: f64 = (0..raw.len())
        .map(|m| wrap(raw[(m + 1) % raw.len()] - raw[m]))
        .sum();
    let step = std::f64::consts::TAU / raw.len() as f64 * turn.signum();
    (0..raw.len()).map(|m| raw[0] + step * m as f64).collect()
}

/// Projects a point of a [-1, 1]² square's border onto a superellipse.
fn rounded(u: f64, v: f64, power: f64) -> (f64, f64) {
    let n = (u.abs().powf(power) + v.abs().powf(power)).powf(-1.0 / power);
    (u * n, v * n)
}

/// An elliptical ring across the palm axis at `x`: points and progress.
struct Section {
    x: f64,
    centre: (f64, f64),
    half: (f64, f64),
}

impl Section {
    /// Point at angle `phi` (in normalised (z, y) coordinates, radians).
    fn point(&self, phi: f64, power: f64) -> DVec3 {
        let (u, v) = rounded(phi.cos(), phi.sin(), power);
        DVec3::new(
            self.x,
            self.centre.1 + self.half.1 * v,
            self.centre.0 + self.half.0 * u,
        )
    }
}

/// Angle at which the palm rings start: their (col 0, row 0) corner, radial
/// and palmar. They run clockwise in (z, y): radial → ulnar along the palm.
const RING_START: f64 = -std::f64::consts::FRAC_PI_4;

struct Built {
    mesh: Mesh,
    design: Design,
    /// Construction index of each fingertip apex (thumb, index, middle, ring, pinky).
    tips: [usize; 5],
}

fn build() -> Built {
    let design = Design::new();
    let mut mesh = Mesh::default();
    let palm_ring = rect_loop(0, 0, PALM_COLS, PALM_ROWS);
    debug_assert_eq!(palm_ring.len(), PALM_RING);

    // --- Wrist: the opening and the wrist ring.
    let opening = Section {
        x: 0.108,
        centre: (0.0045, 0.0),
        half: (0.0265, 0.0145),
    };
    let wrist = Section {
        x: 0.097,
        centre: (0.0045, 0.0),
        half: (0.0285, 0.0153),
    };
    let mut wrist_rings: Vec<(Vec<usize>, Vec<f64>)> = Vec::new();
    for (section, n) in [(&opening, WRIST_OPENING), (&wrist, WRIST_RING)] {
        let progress: Vec<f64> = (0..n).map(|m| m as f64 / n as f64).collect();
        let ids = progress
            .iter()
            .map(|&p| {
                let phi = RING_START - p * std::f64::consts::TAU;
                mesh.vertex(section.point(phi, 2.8), Part::Palm)
            })
            .collect();
        wrist_rings.push((ids, progress));
    }

    // --- Finger roots (needed by the knuckle ring's geometry).
    let root_loops: Vec<Vec<(i64, i64)>> = (0..4).map(|f| rect_loop(1 + 4 * f, 1, 3, 3)).collect();
    let root_angles: Vec<Vec<f64>> = root_loops
        .iter()
        .map(|lp| {
            // Grid columns run toward the ulnar side (−side), rows dorsally.
            let raw: Vec<f64> = lp
                .iter()
                .map(|&(c, r)| {
                    let c0 = lp[0].0 as f64 + 1.5;
                    (r as f64 - 2.5).atan2(-(c as f64 - c0))
                })
                .collect();
            ring_angles(&raw)
        })
        .collect();
    let root_point = |f: usize, col: i64, row: i64| -> DVec3 {
        let m = root_loops[f]
            .iter()
            .position(|&cr| cr == (col, row))
            .expect("a point of the finger's root loop");
        design.fingers[f].ring_point(0.0, root_angles[f][m])
    };

    // --- Palm rings: station 0 is a rounded box at the wrist end; the last
    // (knuckle) ring hugs the finger roots; stations in between blend.
    let station0 = Section {
        x: 0.086,
        centre: (0.0045, 0.0005),
        half: (0.0295, 0.0158),
    };
    let knuckle_point = |col: i64, row: i64| -> DVec3 {
        let f = ((col - 1).clamp(0, 15) / 4) as usize;
        let (t, e, d) = design.fingers[f].frame(0.0);
        let near = root_point(f, col.clamp(1, 16), row.clamp(1, 4));
        let mut p = near;
        if col == 0 {
            p += e * 0.0035 - t * 0.005;
        } else if col == PALM_COLS {
            p += -e * 0.0035 - t * 0.005;
        }
        if row == 0 {
            p += -t * 0.006 - d * 0.0035;
        } else if row == PALM_ROWS {
            p += -t * 0.004 + d * 0.002;
        }
        p
    };
    let thumb_interior: Vec<(i64, i64)> = (1..THUMB_AROUND)
        .flat_map(|a| (1..THUMB_ALONG).map(move |k| (THUMB_FIRST_POINT + a, k)))
        .map(|(i, k)| (i.rem_euclid(PALM_RING as i64), k))
        .collect();
    let mut palm: Vec<Vec<Option<usize>>> = Vec::new();
    for k in 0..PALM_STATIONS {
        let t = k as f64 / (PALM_STATIONS - 1) as f64;
        let mut ring = Vec::new();
        for (i, &(col, row)) in palm_ring.iter().enumerate() {
            if thumb_interior.contains(&(i as i64, k as i64)) {
                ring.push(None);
                continue;
            }
            let u = 1.0 - 2.0 * col as f64 / PALM_COLS as f64;
            let v = -1.0 + 2.0 * row as f64 / PALM_ROWS as f64;
            let (ru, rv) = rounded(u, v, 3.0);
            let start = DVec3::new(
                station0.x,
                station0.centre.1 + station0.half.1 * rv,
                station0.centre.0 + station0.half.0 * ru,
            );
            let end = knuckle_point(col, row);
            let mut p = start.lerp(end, t);
            // Slightly fuller between the two ends, as a palm is.
            let centre = DVec3::new(p.x, 0.0015, -0.004);
            p += (p - centre)
                * DVec3::new(0.0, 1.0, 1.0)
                * (0.05 * (std::f64::consts::PI * t).sin());
            ring.push(Some(mesh.vertex(p, Part::Palm)));
        }
        palm.push(ring);
    }
    let palm_id = |k: usize, i: i64| -> usize {
        palm[k][i.rem_euclid(PALM_RING as i64) as usize]
            .expect("a palm vertex outside the thumb root")
    };

    // --- Fingers: root ring, rings, apex.
    let mut tips = [0usize; 5];
    let mut finger_rings: Vec<Vec<Vec<usize>>> = Vec::new();
    for (f, chain) in design.fingers.iter().enumerate() {
        let angles = &root_angles[f];
        let mut rings = Vec::new();
        debug_assert_eq!(angles.len(), TUBE_RING);
        let root: Vec<usize> = angles
            .iter()
            .map(|&a| {
                let part = Part::Tube {
                    chain: f,
                    s: 0.0,
                    centre: chain.point(0.0),
                };
                mesh.vertex(chain.ring_point(0.0, a), part)
            })
            .collect();
        rings.push(root);
        for s in chain.ring_stations() {
            let centre = chain.point(s);
            let ring = angles
                .iter()
                .map(|&a| {
                    mesh.vertex(
                        chain.ring_point(s, a),
                        Part::Tube {
                            chain: f,
                            s,
                            centre,
                        },
                    )
                })
                .collect();
            rings.push(ring);
        }
        let end = chain.length();
        tips[1 + f] = mesh.vertex(
            chain.point(end),
            Part::Tube {
                chain: f,
                s: end,
                centre: chain.point(end),
            },
        );
        finger_rings.push(rings);
    }

    // --- Thumb: its root is the border of a hole in the palm's quads.
    let thumb_loop: Vec<usize> = rect_loop(THUMB_FIRST_POINT, 0, THUMB_AROUND, THUMB_ALONG)
        .into_iter()
        .map(|(i, k)| palm_id(k as usize, i))
        .collect();
    let thumb = &design.thumb;
    let thumb_angles = {
        let (_, e, d) = thumb.frame(0.0);
        let raw: Vec<f64> = thumb_loop
            .iter()
            .map(|&v| {
                let q = mesh.pos[v] - thumb.points[0];
                q.dot(d).atan2(q.dot(e))
            })
            .collect();
        ring_angles(&raw)
    };
    let mut thumb_rings = vec![thumb_loop.clone()];
    for s in thumb.ring_stations() {
        let centre = thumb.point(s);
        let ring = thumb_angles
            .iter()
            .map(|&a| {
                mesh.vertex(
                    thumb.ring_point(s, a),
                    Part::Tube {
                        chain: 4,
                        s,
                        centre,
                    },
                )
            })
            .collect();
        thumb_rings.push(ring);
    }
    let end = thumb.length();
    tips[0] = mesh.vertex(
        thumb.point(end),
        Part::Tube {
            chain: 4,
            s: end,
            centre: thumb.point(end),
        },
    );

    // --- Faces. Wrist zippers.
    let (open_ids, open_p) = &wrist_rings[0];
    let (wrist_ids, wrist_p) = &wrist_rings[1];
    mesh.zipper(open_ids, open_p, wrist_ids, wrist_p);
    let station0_ids: Vec<usize> = (0..PALM_RING as i64).map(|i| palm_id(0, i)).collect();
    let station0_p: Vec<f64> = palm_ring
        .iter()
        .map(|&(col, row)| {
            let u = 1.0 - 2.0 * col as f64 / PALM_COLS as f64;
            let v = -1.0 + 2.0 * row as f64 / PALM_ROWS as f64;
            (RING_START - v.atan2(u)).rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU
        })
        .collect();
    mesh.zipper(wrist_ids, wrist_p, &station0_ids, &station0_p);

    // Palm tube, less the thumb's root.
    let in_thumb_root = |i: i64, k: i64| {
        let a = (i - THUMB_FIRST_POINT).rem_euclid(PALM_RING as i64);
        a < THUMB_AROUND && k < THUMB_ALONG
    };
    for k in 0..PALM_STATIONS - 1 {
        for i in 0..PALM_RING as i64 {
            if in_thumb_root(i, k as i64) {
                continue;
            }
            mesh.quad(
                palm_id(k, i),
                palm_id(k, i + 1),
                palm_id(k + 1, i + 1),
                palm_id(k + 1, i),
            );
        }
    }

    // Knuckle end: the grid less the finger holes.
    let last = PALM_STATIONS - 1;
    let cap_id = |col: i64, row: i64| -> usize {
        if let Some(i) = palm_ring.iter().position(|&cr| cr == (col, row)) {
            return palm_id(last, i as i64);
        }
        let f = ((col - 1) / 4) as usize;
        let m = root_loops[f]
            .iter()
            .position(|&cr| cr == (col, row))
            .expect("knuckle-end point on a finger root");
        finger_rings[f][0][m]
    };
    for col in 0..PALM_COLS {
        for row in 0..PALM_ROWS {
            let in_hole = (1..PALM_COLS - 1).contains(&col)
                && (col - 1) % 4 < 3
                && (1..PALM_ROWS - 1).contains(&row);
            if in_hole {
                continue;
            }
            let q = [
                cap_id(col, row),
                cap_id(col + 1, row),
                cap_id(col + 1, row + 1),
                cap_id(col, row + 1),
            ];
            mesh.quad(q[0], q[1], q[2], q[3]);
        }
    }

    // Tubes and tips.
    for (f, rings) in finger_rings.iter().enumerate() {
        for w in rings.windows(2) {
            mesh.strip(&w[0], &w[1]);
        }
        fan(&mut mesh, rings.last().unwrap(), tips[1 + f]);
    }
    for w in thumb_rings.windows(2) {
        mesh.strip(&w[0], &w[1]);
    }
    fan(&mut mesh, thumb_rings.last().unwrap(), tips[0]);

    orient_outward(&mut mesh);
    Built { mesh, design, tips }
}

fn fan(mesh: &mut Mesh, ring: &[usize], apex: usize) {
    for m in 0..ring.len() {
        mesh.faces.push([ring[m], ring[(m + 1) % ring.len()], apex]);
    }
}

/// Makes neighbouring triangles traverse their shared edge in opposite
/// directions (flood fill), then flips everything if the enclosed volume
/// (wrist opening fanned shut) is negative, so normals point outward.
fn orient_outward(mesh: &mut Mesh) {
    use std::collections::HashMap;
    let mut by_edge: HashMap<(usize, usize), Vec<usize>> = HashMap::new();
    for (f, tri) in mesh.faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            by_edge.entry((a.min(b), a.max(b))).or_default().push(f);
        }
    }
    let directed =
        |tri: &[usize; 3], a: usize, b: usize| (0..3).any(|k| tri[k] == a && tri[(k + 1) % 3] == b);
    let mut done = vec![false; mesh.faces.len()];
    let mut stack = vec![0usize];
    done[0] = true;
    while let Some(f) = stack.pop() {
        let tri = mesh.faces[f];
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            for &g in &by_edge[&(a.min(b), a.max(b))] {
                if g == f || done[g] {
                    continue;
                }
                if directed(&mesh.faces[g], a, b) {
                    mesh.faces[g].swap(1, 2);
                }
                done[g] = true;
                stack.push(g);
            }
        }
    }
    let boundary: Vec<(usize, usize)> = by_edge
        .iter()
        .filter(|(_, fs)| fs.len() == 1)
        .map(|(&e, _)| e)
        .collect();
    let centre = boundary
        .iter()
        .map(|&(a, b)| mesh.pos[a] + mesh.pos[b])
        .sum::<DVec3>()
        / (2 * boundary.len().max(1)) as f64;
    // Signed volume of the closed surface: triangles plus the opening's fan.
    let mut volume = 0.0;
    for tri in &mesh.faces {
        let [a, b, c] = tri.map(|v| mesh.pos[v] - centre);
        volume += a.dot(b.cross(c));
    }
    if volume < 0.0 {
        for tri in &mut mesh.faces {
            tri.swap(1, 2);
        }
    }
}

/// Final vertex ids: fingertip apexes at MANO's ids, every other vertex in
/// construction order around them.
fn numbering(count: usize, tips: &[usize; 5]) -> Vec<usize> {
    let reserved: Vec<usize> = MANO_FINGERTIPS.iter().map(|&t| t as usize).collect();
    let mut id = vec![usize::MAX; count];
    for (tip, &target) in tips.iter().zip(&reserved) {
        id[*tip] = target;
    }
    let mut free = (0..count).filter(|i| !reserved.contains(i));
    for slot in id.iter_mut() {
        if *slot == usize::MAX {
            *slot = free.next().expect("as many ids as vertices");
        }
    }
    id
}

/// Non-negative weights summing to 1 over vertices near `joint` whose
/// weighted mean is `joint` (a Gaussian kernel over the nearest vertices,
/// tilted to hit the joint exactly; more vertices until no weight is negative).
fn regress(pos: &[DVec3], joint: DVec3) -> Vec<(usize, f64)> {
    let mut order: Vec<usize> = (0..pos.len()).collect();
    order.sort_by(|&a, &b| {
        pos[a]
            .distance_squared(joint)
            .total_cmp(&pos[b].distance_squared(joint))
    });
    for k in (16..pos.len()).step_by(8) {
        let near = &order[..k];
        let sigma = pos[near[k / 2]].distance(joint).max(1e-4);
        let w: Vec<f64> = near
            .iter()
            .map(|&v| (-(pos[v].distance_squared(joint)) / (2.0 * sigma * sigma)).exp())
            .collect();
        let total: f64 = w.iter().sum();
        let w: Vec<f64> = w.iter().map(|x| x / total).collect();
        let mean: DVec3 = near.iter().zip(&w).map(|(&v, &x)| pos[v] * x).sum();
        let mut cov = glam::DMat3::ZERO;
        for (&v, &x) in near.iter().zip(&w) {
            let q = pos[v] - mean;
            cov += glam::DMat3::from_cols(q * q.x, q * q.y, q * q.z) * x;
        }
        cov += glam::DMat3::IDENTITY * 1e-12;
        let lambda = cov.inverse() * (joint - mean);
        let tilted: Vec<f64> = near
            .iter()
            .zip(&w)
            .map(|(&v, &x)| x * (1.0 + (pos[v] - mean).dot(lambda)))
            .collect();
        if tilted.iter().all(|&x| x >= 0.0) {
            return near.iter().copied().zip(tilted).collect();
        }
    }
    panic!("no non-negative regressor for joint {joint:?}");
}

/// Skinning weights [V][16].
fn skinning(design: &Design, pos: &[DVec3], part: &[Part]) -> Vec<[f64; NUM_JOINTS]> {
    let chains = design.chains();
    let finger_z: Vec<f64> = design.fingers.iter().map(|c| c.points[0].z).collect();
    pos.iter()
        .zip(part)
        .map(|(&p, part)| {
            let mut w = [0.0; NUM_JOINTS];
            match *part {
                Part::Tube { chain, s, .. } => {
                    let c = chains[chain];
                    let cw = c.weights(s);
                    w[WRIST] = cw[0];
                    for k in 0..3 {
                        w[c.first_joint + k] = cw[k + 1];
                    }
                }
                Part::Palm => {
                    // Toward the knuckles a palm vertex follows the first
                    // joint of the finger(s) it lies in line with; near the
                    // thumb's root, the thumb's first joint.
                    for (f, c) in design.fingers.iter().enumerate() {
                        let s = (p - c.points[0]).dot(c.dir(0));
                        w[c.first_joint] = c.root_share(s) * lateral(&finger_z, f, p.z);
                    }
                    let t = &design.thumb;
                    let q = p - t.points[0];
                    let s = q.dot(t.dir(0));
                    let off_axis = (q - t.dir(0) * s).length();
                    w[t.first_joint] = t.root_share(s) * (1.0 - smooth((off_axis - 0.020) / 0.012));
                    let total: f64 = w.iter().sum();
                    if total > 1.0 {
                        w.iter_mut().for_each(|x| *x /= total);
                    }
                    w[WRIST] = 1.0 - w.iter().sum::<f64>();
                }
            }
            w
        })
        .collect()
}

/// Share of finger `f` at width position `z`: piecewise-linear hats over the
/// knuckles (radial to ulnar, so z decreases), clamped at the ends.
fn lateral(finger_z: &[f64], f: usize, z: f64) -> f64 {
    let n = finger_z.len();
    let hat = |lo: Option<f64>, mid: f64, hi: Option<f64>| -> f64 {
        // lo is the neighbour with larger z (radial), hi with smaller z.
        if z >= mid {
            lo.map_or(1.0, |l| ((l - z) / (l - mid)).clamp(0.0, 1.0))
        } else {
            hi.map_or(1.0, |h| ((z - h) / (mid - h)).clamp(0.0, 1.0))
        }
    };
    hat(
        (f > 0).then(|| finger_z[f - 1]),
        finger_z[f],
        (f + 1 < n).then(|| finger_z[f + 1]),
    )
}

/// The raw shape fields (metres per unit β), before orthogonalisation.
fn shape_fields(
    design: &Design,
    pos: &[DVec3],
    part: &[Part],
    w: &[[f64; NUM_JOINTS]],
) -> Vec<Vec<DVec3>> {
    let chains = design.chains();
    let member = |v: usize, c: &Chain| -> f64 { (0..3).map(|k| w[v][c.first_joint + k]).sum() };
    let along = |c: &Chain| (c.points[3] - c.points[0]).normalize();
    // Displacement of a palm-like region, carried rigidly by the fingers and thumb.
    let carried = |v: usize, f: &dyn Fn(DVec3) -> DVec3| -> DVec3 {
        let mut d = f(pos[v]) * w[v][WRIST];
        for c in chains {
            d += f(c.points[0]) * member(v, c);
        }
        d
    };
    let tube = |v: usize| -> Option<(usize, f64, DVec3)> {
        match part[v] {
            Part::Tube { chain, s, centre } => Some((chain, s, centre)),
            Part::Palm => None,
        }
    };
    let finger_length = |v: usize, chain: usize, gain: f64| -> DVec3 {
        match tube(v) {
            Some((c, s, _)) if c == chain => along(chains[c]) * (gain * s),
            _ => DVec3::ZERO,
        }
    };
    let radial = |v: usize| -> Option<(usize, f64, DVec3)> {
        tube(v).map(|(c, s, centre)| (c, s, pos[v] - centre))
    };
    let n = pos.len();
    let field = |f: &dyn Fn(usize) -> DVec3| -> Vec<DVec3> { (0..n).map(f).collect() };
    let t1 = design.thumb.points[0];
    vec![
        // 1. Overall size, about the wrist: +4% per unit.
        field(&|v| (pos[v] - WRIST_JOINT) * 0.04),
        // 2. Finger length: +8% per unit along each finger.
        field(&|v| (0..4).map(|f| finger_length(v, f, 0.08)).sum()),
        // 3. Palm width: +7%, fingers and thumb carried with their roots.
        field(&|v| carried(v, &|p| DVec3::Z * (0.07 * (p.z - WRIST_JOINT.z)))),
        // 4. Palm length: +8% from the wrist.
        field(&|v| carried(v, &|p| DVec3::X * (0.08 * (p.x - WRIST_JOINT.x)))),
        // 5. Finger and thumb thickness: +10%.
        field(&|v| {
            radial(v).map_or(DVec3::ZERO, |(_, s, r)| {
                r * (0.10 * smooth((s - 0.004) / 0.006))
            })
        }),
        // 6. Thumb length: +10% of the thumb's axis, from its first joint.
        field(&|v| match tube(v) {
            Some((4, _, centre)) => (centre - t1) * 0.10,
            _ => DVec3::ZERO,
        }),
        // 7. Palm thickness: +12%.
        field(&|v| DVec3::Y * (0.12 * w[v][WRIST] * (pos[v].y - 0.0015))),
        // 8. Index longer, ring shorter (the 2D:4D ratio).
        field(&|v| finger_length(v, 0, 0.06) - finger_length(v, 2, 0.06)),
        // 9. Pinky length: +10%.
        field(&|v| finger_length(v, 3, 0.10)),
        // 10. Taper: fingers and thumb thinner toward the tips.
        field(&|v| {
            radial(v).map_or(DVec3::ZERO, |(c, s, r)| {
                r * (-0.3 * (s / chains[c].length() - 0.3).max(0.0))
            })
        }),
    ]
}

/// Gram–Schmidt over the flattened fields, in order, keeping each field's
/// own size (the part along earlier fields is removed, not renormalised).
fn orthogonalise(fields: Vec<Vec<DVec3>>) -> Vec<Vec<DVec3>> {
    let dot = |a: &[DVec3], b: &[DVec3]| -> f64 { a.iter().zip(b).map(|(x, y)| x.dot(*y)).sum() };
    let mut out: Vec<Vec<DVec3>> = Vec::new();
    for mut f in fields {
        for g in &out {
            let k = dot(&f, g) / dot(g, g);
            for (x, y) in f.iter_mut().zip(g) {
                *x -= *y * k;
            }
        }
        out.push(f);
    }
    out
}

/// posedirs [V][3][135]: for each non-root joint j, vertices blended between
/// j and its parent get δ = −κ·sym(R_j − I)·(v − J_j) — for a rotation by θ,
/// κ(1 − cos θ) of the offset across the axis, restoring the radius LBS
/// shrinks there — plus a dorsal knuckle lift ∝ (3 − trace R_j) = 2(1 − cos θ).
fn pose_correctives(
    joints: &[DVec3; NUM_JOINTS],
    pos: &[DVec3],
    part: &[Part],
    w: &[[f64; NUM_JOINTS]],
) -> Vec<f64> {
    const RESTORE: f64 = 0.35;
    const LIFT: f64 = 0.0008;
    let nf = NUM_POSE_FEATURES;
    let mut out = vec![0.0; pos.len() * 3 * nf];
    for j in 1..NUM_JOINTS {
        let parent = MANO_PARENTS[j] as usize;
        let base = 9 * (j - 1);
        for v in 0..pos.len() {
            let blend = 4.0 * w[v][parent] * w[v][j];
            if blend <= 1e-6 {
                continue;
            }
            let p = pos[v] - joints[j];
            let kappa = RESTORE * blend;
            for c in 0..3 {
                for d in 0..3 {
                    // δ_c = −κ/2 Σ_d (F_cd + F_dc) p_d
                    out[(v * 3 + c) * nf + base + 3 * c + d] -= 0.5 * kappa * p[d];
                    out[(v * 3 + c) * nf + base + 3 * d + c] -= 0.5 * kappa * p[d];
                }
            }
            // Knuckle lift on the back of the finger: −LIFT·(trace(R) − 3)·n.
            if let Part::Tube { centre, .. } = part[v] {
                let r = pos[v] - centre;
                let dorsal = r.normalize_or_zero().dot(DORSAL).max(0.0);
                let n = r.normalize_or_zero();
                for c in 0..3 {
                    for d in 0..3 {
                        out[(v * 3 + c) * nf + base + 4 * d] -= LIFT * blend * dorsal * n[c];
                    }
                }
            }
        }
    }
    out
}

/// The procedural right hand as a MANO asset (≈ a few ms to build).
pub fn right_hand() -> ManoAsset {
    let Built { mesh, design, tips } = build();
    let n = mesh.pos.len();
    assert_eq!(n, NUM_VERTS, "procedural hand vertex count");
    assert_eq!(mesh.faces.len(), NUM_FACES, "procedural hand face count");
    let id = numbering(n, &tips);
    let mut pos = vec![DVec3::ZERO; n];
    let mut part = vec![Part::Palm; n];
    for c in 0..n {
        pos[id[c]] = mesh.pos[c];
        part[id[c]] = mesh.part[c];
    }
    let faces: Vec<[u32; 3]> = mesh
        .faces
        .iter()
        .map(|tri| tri.map(|v| id[v] as u32))
        .collect();

    let joints = design.joints();
    let mut j_regressor = vec![0.0f32; NUM_JOINTS * n];
    for (j, &q) in joints.iter().enumerate() {
        for (v, x) in regress(&pos, q) {
            j_regressor[j * n + v] = x as f32;
        }
    }
    let w = skinning(&design, &pos, &part);
    let fields = orthogonalise(shape_fields(&design, &pos, &part, &w));
    let mut shapedirs = vec![0.0f32; n * 3 * NUM_BETAS];
    for (l, field) in fields.iter().enumerate() {
        for (v, d) in field.iter().enumerate() {
            for c in 0..3 {
                shapedirs[(v * 3 + c) * NUM_BETAS + l] = d[c] as f32;
            }
        }
    }
    let posedirs = pose_correctives(&joints, &pos, &part, &w)
        .into_iter()
        .map(|x| x as f32)
        .collect();
    ManoAsset {
        arrays: ManoArrays {
            v_template: pos
                .iter()
                .flat_map(|p| p.to_array())
                .map(|x| x as f32)
                .collect(),
            shapedirs,
            posedirs,
            j_regressor,
            weights: w.iter().flatten().map(|&x| x as f32).collect(),
            parents: MANO_PARENTS.to_vec(),
        },
        faces,
        hands_components: None,
        hands_mean: None,
    }
}
