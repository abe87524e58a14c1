//! Procedural drawings of the thesis' eight office objects (section 4.2, Figure 12), each a
//! parametric front or side view built from [`Stroke`]s, floor at `y = 0`, about one unit
//! wide, `y` pointing down (so the object lies at negative `y`).
//!
//! Every proportion is drawn by [`Vary`]: uniformly in a range around its midpoint, the
//! range shrunk by the variation strength `v` (at `v = 0` every object is its class'
//! canonical drawing; at `v = 1` the full ranges below are used). Variants (e.g. pedestal,
//! cabinet or wall-hung sink) are chosen with probabilities that also scale with `v`.
//! What varies, per class:
//!
//! - **sink**: basin width 0.6–1.0 and depth 0.15–0.35, rim 0.04–0.09, tap height
//!   0.12–0.30, spout 0.08–0.20 and offset ±0.15, knobs or not; pedestal, vanity cabinet
//!   (doors, knobs) or wall-hung with a drain pipe; support 0.35–0.70 high.
//! - **stairs**: 3–8 steps, slope (rise/run) 0.55–1.2; side profile with or without a
//!   handrail and tread lines, or (30 %) a front view of risers narrowing upwards.
//! - **printer**: body height 0.30–0.60 (width 1), paper tray 0.12–0.35 high and 0.45–0.8 wide
//!   (75 %), scanner lid (35 %), output slot (width, height, thickness), control panel,
//!   cassette seam (60 %).
//! - **fridge**: height/width 1.5–2.6; top freezer, bottom freezer or side-by-side, split
//!   position, handle length and width, feet.
//! - **sofa**: legs 0–0.08, seat 0.15–0.28, back 0.15–0.40 above the seat, arms 0.03–0.20
//!   high and 0.06–0.15 wide, rounded arms (50 %), 1–3 cushions (seams).
//! - **chair**: front view (35 %), side view (35 %) or office chair (30 %); seat height 0.40–0.55
//!   and width/depth, back 0.35–0.65 high, recline, leg width and splay, slatted back (30 %).
//! - **table**: height 0.35–0.80 (width 1), top thickness 0.03–0.08, leg width and inset;
//!   two legs, four legs with a perspective top (40 %), or a pedestal (15 %); apron (40 %).
//! - **monitor**: aspect 1.2–1.9, bezel 0.02–0.08 (bottom up to twice that), neck 0–0.25
//!   high and 0.05–0.15 wide, base 0.25–0.6 wide, a lighter window on the screen (30 %).

use crate::class::OfficeClass;
use crate::sketch::{Part, Stroke};
use rand::Rng;
use std::f64::consts::PI;

/// Draws parameters with a strength `v` in [0, 1]. Every method draws exactly one number,
/// so that the variation strength never shifts the random stream.
pub struct Vary<'a, R: Rng> {
    pub rng: &'a mut R,
    pub v: f64,
}

impl<R: Rng> Vary<'_, R> {
    /// Uniform in `[lo, hi]` shrunk about its midpoint by `v`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        let u: f64 = self.rng.random();
        (lo + hi) / 2.0 + (u - 0.5) * (hi - lo) * self.v
    }

    /// An integer in `lo..=hi` (shrunk about the midpoint by `v`).
    pub fn int(&mut self, lo: usize, hi: usize) -> usize {
        let x = self.range(lo as f64 - 0.499, hi as f64 + 0.499);
        (x.round() as usize).clamp(lo, hi)
    }

    /// True with probability `p · v` (never at `v = 0`: the canonical drawing).
    pub fn chance(&mut self, p: f64) -> bool {
        self.rng.random::<f64>() < p * self.v
    }
}

/// The strokes of one `class` object with proportions drawn from `r`.
pub fn strokes<R: Rng>(class: OfficeClass, r: &mut Vary<R>) -> Vec<Stroke> {
    match class {
        OfficeClass::Sink => sink(r),
        OfficeClass::Stairs => stairs(r),
        OfficeClass::Printer => printer(r),
        OfficeClass::Fridge => fridge(r),
        OfficeClass::Sofa => sofa(r),
        OfficeClass::Chair => chair(r),
        OfficeClass::Table => table(r),
        OfficeClass::Monitor => monitor(r),
    }
}

fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Part {
    Part::Rect(x0.min(x1), y0.min(y1), x0.max(x1), y0.max(y1))
}

fn seg(a: (f64, f64), b: (f64, f64), w: f64) -> Part {
    Part::Seg(a, b, w)
}

/// The lower half of the ellipse centred at `(0, y)` (a basin seen from the front).
fn half_ellipse(y: f64, rx: f64, ry: f64) -> Part {
    let pts = (0..=16)
        .map(|i| {
            let t = PI * f64::from(i) / 16.0;
            (rx * t.cos(), y + ry * t.sin())
        })
        .collect();
    Part::Poly(pts)
}

fn sink<R: Rng>(r: &mut Vary<R>) -> Vec<Stroke> {
    let (bw, bd, rim) = (r.range(0.6, 1.0), r.range(0.15, 0.35), r.range(0.04, 0.09));
    let (tap_h, spout, tap_x) = (r.range(0.12, 0.3), r.range(0.08, 0.2), r.range(-0.15, 0.15));
    let (support_h, tap_w, knobs) = (r.range(0.35, 0.7), r.range(0.025, 0.05), r.chance(0.5));
    let u: f64 = r.rng.random();
    // Variant: 0 pedestal (canonical), 1 vanity cabinet, 2 wall-hung.
    let variant = if u < 0.35 * r.v {
        1
    } else if u < 0.6 * r.v {
        2
    } else {
        0
    };
    let rim_bottom = -support_h - bd;
    let rim_top = rim_bottom - rim;
    let mut s = Vec::new();
    match variant {
        1 => {
            s.push(Stroke::body(rect(-bw / 2.0, rim_bottom, bw / 2.0, 0.0)));
            s.push(Stroke::detail(half_ellipse(
                rim_bottom,
                bw * 0.42,
                bd * 0.8,
            )));
            s.push(Stroke::detail(seg(
                (0.0, -support_h + 0.05),
                (0.0, -0.03),
                0.02,
            )));
            s.push(Stroke::detail(Part::Ellipse(
                0.06,
                -support_h * 0.6,
                0.025,
                0.025,
            )));
        }
        2 => {
            s.push(Stroke::body(half_ellipse(rim_bottom, bw / 2.0, bd)));
            let pipe_end = -support_h * 0.4;
            s.push(Stroke::line(seg((0.0, -support_h), (0.0, pipe_end), tap_w)));
        }
        _ => {
            s.push(Stroke::body(half_ellipse(rim_bottom, bw / 2.0, bd)));
            let col = bw * 0.14;
            s.push(Stroke::body(Part::Poly(vec![
                (-col, -support_h - bd * 0.3),
                (col, -support_h - bd * 0.3),
                (col * 1.5, 0.0),
                (-col * 1.5, 0.0),
            ])));
        }
    }
    s.push(Stroke::body(rect(-bw / 2.0, rim_top, bw / 2.0, rim_bottom)));
    let top = rim_top - tap_h;
    s.push(Stroke::line(seg((tap_x, rim_top), (tap_x, top), tap_w)));
    s.push(Stroke::line(seg((tap_x, top), (tap_x + spout, top), tap_w)));
    s.push(Stroke::line(seg(
        (tap_x + spout, top),
        (tap_x + spout, top + 0.05),
        tap_w,
    )));
    if knobs {
        for dx in [-0.09, 0.09] {
            let k = Part::Ellipse(tap_x + dx, rim_top - 0.02, 0.035, 0.02);
            s.push(Stroke::line(k));
        }
    }
    s
}

fn stairs<R: Rng>(r: &mut Vary<R>) -> Vec<Stroke> {
    let n = r.int(3, 8);
    let slope = r.range(0.55, 1.2);
    let (front, rail, treads) = (r.chance(0.3), r.chance(0.5), r.chance(0.4));
    let taper = r.range(0.0, 0.12);
    let run = 1.0 / n as f64;
    let rise = slope * run;
    if front {
        return stairs_front(n, rise, taper);
    }
    let mut pts = vec![(0.0, 0.0)];
    for i in 0..n {
        let (x, y) = (i as f64 * run, -(i as f64) * rise);
        pts.extend([(x, y - rise), (x + run, y - rise)]);
    }
    pts.push((1.0, 0.0));
    let mut s = vec![Stroke::body(Part::Poly(pts))];
    if treads {
        for i in 0..n {
            let (x, y) = (i as f64 * run, -((i + 1) as f64) * rise);
            s.push(Stroke::detail(seg((x, y), (x + run, y), 0.015)));
        }
    }
    if rail {
        let h = r.range(0.2, 0.35);
        let a = (0.5 * run, -rise - h);
        let b = ((n as f64 - 0.5) * run, -(n as f64) * rise - h);
        s.push(Stroke::line(seg(a, b, 0.03)));
        s.push(Stroke::line(seg(a, (a.0, a.1 + h), 0.02)));
        s.push(Stroke::line(seg(b, (b.0, b.1 + h), 0.02)));
    }
    s
}

/// Risers seen from the front: `n` bars, each `taper` narrower than the one below, with a
/// dark tread seam on top of each.
fn stairs_front(n: usize, rise: f64, taper: f64) -> Vec<Stroke> {
    let mut s = Vec::new();
    for i in 0..n {
        let half = 0.5 * (1.0 - taper * i as f64 / n as f64);
        let (y0, y1) = (-((i + 1) as f64) * rise, -(i as f64) * rise);
        s.push(Stroke::body(rect(-half, y0, half, y1)));
        s.push(Stroke::detail(seg((-half, y0), (half, y0), rise * 0.15)));
    }
    s
}

fn printer<R: Rng>(r: &mut Vary<R>) -> Vec<Stroke> {
    let h = r.range(0.3, 0.6);
    let (tray, lid) = (r.chance(0.75), r.chance(0.35));
    let (tray_h, tray_w, lean) = (r.range(0.12, 0.35), r.range(0.45, 0.8), r.range(-0.1, 0.1));
    let (slot_w, slot_y, slot_t) = (r.range(0.5, 0.85), r.range(0.45, 0.7), r.range(0.02, 0.05));
    let (panel_w, panel_h, panel_x) = (r.range(0.1, 0.25), r.range(0.04, 0.08), r.range(0.1, 0.2));
    let seam = r.chance(0.6);
    let mut s = vec![Stroke::body(rect(-0.5, -h, 0.5, 0.0))];
    let mut top = -h;
    if lid {
        let t = r.range(0.05, 0.1);
        s.push(Stroke::body(rect(-0.52, top - t, 0.52, top)));
        top -= t;
    }
    if tray {
        let (a, b) = (-tray_w / 2.0, tray_w / 2.0);
        s.push(Stroke::body(Part::Poly(vec![
            (a, top),
            (b, top),
            (b + lean, top - tray_h),
            (a + lean, top - tray_h),
        ])));
    }
    let sy = -h * slot_y;
    s.push(Stroke::detail(rect(
        -slot_w / 2.0,
        sy - slot_t,
        slot_w / 2.0,
        sy,
    )));
    let py = -h + 0.04;
    let px = 0.5 - panel_x - panel_w;
    s.push(Stroke::detail(rect(px, py, px + panel_w, py + panel_h)));
    if seam {
        s.push(Stroke::detail(seg(
            (-0.45, -h * 0.2),
            (0.45, -h * 0.2),
            0.015,
        )));
    }
    s
}

fn fridge<R: Rng>(r: &mut Vary<R>) -> Vec<Stroke> {
    let h = r.range(1.5, 2.6);
    let u: f64 = r.rng.random();
    let (split_top, split_bottom) = (r.range(0.25, 0.45), r.range(0.55, 0.7));
    let (handle_len, handle_w, handle_x) =
        (r.range(0.1, 0.3), r.range(0.04, 0.07), r.range(0.3, 0.4));
    let (foot, seam_t) = (r.range(0.0, 0.05), r.range(0.02, 0.04));
    let mut s = vec![Stroke::body(rect(-0.5, -h, 0.5, -foot))];
    if foot > 0.02 {
        for x in [-0.4, 0.4] {
            s.push(Stroke::line(rect(x - 0.05, -foot, x + 0.05, 0.0)));
        }
    }
    let handle = |x: f64, y0: f64| Stroke::detail(rect(x, y0, x + handle_w, y0 + handle_len * h));
    if u < 0.2 * r.v {
        // Side by side: a vertical seam and a handle either side of it.
        s.push(Stroke::detail(seg((0.0, -h), (0.0, -foot), seam_t)));
        let y0 = -h * 0.7;
        s.push(handle(0.05, y0));
        s.push(handle(-0.05 - handle_w, y0));
        return s;
    }
    let frac = if u < 0.45 * r.v {
        split_bottom
    } else {
        split_top
    };
    let sy = -h + h * frac;
    s.push(Stroke::detail(seg((-0.5, sy), (0.5, sy), seam_t)));
    let top_len = (handle_len * h).min(h * frac * 0.7);
    s.push(Stroke::detail(rect(
        handle_x,
        sy - top_len - 0.04,
        handle_x + handle_w,
        sy - 0.04,
    )));
    s.push(handle(handle_x, sy + 0.05));
    s
}

fn sofa<R: Rng>(r: &mut Vary<R>) -> Vec<Stroke> {
    let (legs, seat_h, back_h) = (r.range(0.0, 0.08), r.range(0.15, 0.28), r.range(0.15, 0.4));
    let (arm_h, arm_w, round) = (r.range(0.03, 0.2), r.range(0.06, 0.15), r.chance(0.5));
    let cushions = r.int(1, 3);
    let seat_top = -legs - seat_h;
    let mut s = Vec::new();
    if legs > 0.02 {
        for x in [-0.5 + arm_w / 2.0, 0.5 - arm_w / 2.0] {
            s.push(Stroke::line(rect(x - 0.02, -legs, x + 0.02, 0.0)));
        }
    }
    let bx = 0.5 - arm_w * 0.6;
    s.push(Stroke::body(rect(-bx, seat_top - back_h, bx, seat_top)));
    s.push(Stroke::body(rect(
        -0.5 + arm_w,
        seat_top,
        0.5 - arm_w,
        -legs,
    )));
    let arm_top = seat_top - arm_h;
    for x in [-0.5, 0.5 - arm_w] {
        s.push(Stroke::body(rect(x, arm_top, x + arm_w, -legs)));
        if round {
            let e = Part::Ellipse(x + arm_w / 2.0, arm_top, arm_w * 0.6, arm_w * 0.4);
            s.push(Stroke::body(e));
        }
    }
    s.push(Stroke::detail(seg(
        (-0.5 + arm_w, seat_top),
        (0.5 - arm_w, seat_top),
        0.015,
    )));
    let inner = 1.0 - 2.0 * arm_w;
    for i in 1..cushions {
        let x = -0.5 + arm_w + inner * i as f64 / cushions as f64;
        s.push(Stroke::detail(seg(
            (x, seat_top - back_h * 0.9),
            (x, -legs),
            0.015,
        )));
    }
    s
}

fn chair<R: Rng>(r: &mut Vary<R>) -> Vec<Stroke> {
    let u: f64 = r.rng.random();
    let seat_y = -r.range(0.4, 0.55);
    let (seat_w, seat_t, back_h) = (r.range(0.4, 0.7), r.range(0.04, 0.08), r.range(0.35, 0.65));
    let (leg_w, splay, recline) = (r.range(0.03, 0.06), r.range(0.0, 0.06), r.range(0.0, 0.12));
    let slats = r.chance(0.3);
    let p = ChairParts {
        seat_y,
        seat_w,
        seat_t,
        back_h,
        leg_w,
        splay,
        recline,
        slats,
    };
    if u < 0.3 * r.v {
        p.office()
    } else if u < 0.65 * r.v {
        p.side()
    } else {
        p.front()
    }
}

/// The shared proportions of the three chair views.
struct ChairParts {
    seat_y: f64,
    seat_w: f64,
    seat_t: f64,
    back_h: f64,
    leg_w: f64,
    splay: f64,
    recline: f64,
    slats: bool,
}

impl ChairParts {
    fn back(&self, x0: f64, x1: f64) -> Vec<Stroke> {
        let top = self.seat_y - self.back_h;
        if !self.slats {
            return vec![Stroke::body(rect(x0, top, x1, self.seat_y))];
        }
        let w = self.leg_w;
        vec![
            Stroke::line(rect(x0, top, x0 + w, self.seat_y)),
            Stroke::line(rect(x1 - w, top, x1, self.seat_y)),
            Stroke::line(rect(x0, top, x1, top + self.back_h * 0.25)),
            Stroke::line(rect(
                x0,
                top + self.back_h * 0.5,
                x1,
                top + self.back_h * 0.6,
            )),
        ]
    }

    fn front(&self) -> Vec<Stroke> {
        let h = self.seat_w / 2.0;
        let mut s = self.back(-h * 0.9, h * 0.9);
        s.push(Stroke::body(rect(
            -h,
            self.seat_y,
            h,
            self.seat_y + self.seat_t,
        )));
        for x in [-h + self.leg_w / 2.0, h - self.leg_w / 2.0] {
            let foot = x + x.signum() * self.splay;
            let leg = seg((x, self.seat_y + self.seat_t), (foot, 0.0), self.leg_w);
            s.push(Stroke::line(leg));
        }
        s
    }

    fn side(&self) -> Vec<Stroke> {
        let (d, top) = (self.seat_w * 0.8, self.seat_y - self.back_h);
        let rear = (-d / 2.0 + self.leg_w / 2.0, self.seat_y);
        let back_top = (rear.0 - self.recline, top);
        let mut s = vec![
            Stroke::line(seg(rear, back_top, self.leg_w * 1.5)),
            Stroke::body(rect(
                -d / 2.0,
                self.seat_y,
                d / 2.0,
                self.seat_y + self.seat_t,
            )),
        ];
        if !self.slats {
            let pad = (rear.0 - self.recline * 0.3, top + self.back_h * 0.2);
            s.push(Stroke::body(rect(
                pad.0 - 0.02,
                top,
                pad.0 + 0.04,
                self.seat_y - 0.05,
            )));
        }
        for x in [-d / 2.0 + self.leg_w / 2.0, d / 2.0 - self.leg_w / 2.0] {
            let foot = x + x.signum() * self.splay;
            let leg = seg((x, self.seat_y), (foot, 0.0), self.leg_w);
            s.push(Stroke::line(leg));
        }
        s
    }

    fn office(&self) -> Vec<Stroke> {
        let h = self.seat_w / 2.0;
        let top = self.seat_y - self.back_h;
        let gap = 0.05;
        let mut s = vec![
            Stroke::body(Part::Ellipse(
                0.0,
                top + self.back_h * 0.45,
                h * 0.8,
                self.back_h * 0.45,
            )),
            Stroke::line(seg((0.0, self.seat_y - gap), (0.0, -0.05), self.leg_w)),
            Stroke::body(rect(-h, self.seat_y, h, self.seat_y + self.seat_t * 1.5)),
            Stroke::line(seg((0.0, -0.06), (-h - self.splay, -0.03), self.leg_w)),
            Stroke::line(seg((0.0, -0.06), (h + self.splay, -0.03), self.leg_w)),
        ];
        for x in [-h - self.splay, 0.0, h + self.splay] {
            s.push(Stroke::line(Part::Ellipse(x, -0.025, 0.03, 0.025)));
        }
        s
    }
}

fn table<R: Rng>(r: &mut Vary<R>) -> Vec<Stroke> {
    let (h, top_t, leg_w) = (r.range(0.35, 0.8), r.range(0.03, 0.08), r.range(0.02, 0.06));
    let (inset, u) = (r.range(0.0, 0.12), r.rng.random::<f64>());
    let (depth, depth_x, apron) = (r.range(0.04, 0.15), r.range(-0.1, 0.1), r.chance(0.4));
    let mut s = Vec::new();
    let legs_x = [-0.5 + inset + leg_w / 2.0, 0.5 - inset - leg_w / 2.0];
    if u < 0.15 * r.v {
        s.push(Stroke::line(seg((0.0, -h), (0.0, 0.0), leg_w * 2.0)));
        s.push(Stroke::line(seg((-0.25, -0.01), (0.25, -0.01), leg_w)));
    } else if u < 0.55 * r.v {
        // Four legs: the back pair shorter and shifted with the receding top.
        for x in legs_x {
            let xb = x * 0.85 + depth_x;
            s.push(Stroke::line(seg(
                (xb, -h - depth),
                (xb, -depth),
                leg_w * 0.8,
            )));
        }
        s.push(Stroke::body(Part::Poly(vec![
            (-0.5, -h),
            (0.5, -h),
            (0.5 + depth_x, -h - depth),
            (-0.5 + depth_x, -h - depth),
        ])));
    }
    for x in legs_x.iter().filter(|_| u >= 0.15 * r.v) {
        s.push(Stroke::line(seg((*x, -h), (*x, 0.0), leg_w)));
    }
    s.push(Stroke::body(rect(-0.5, -h, 0.5, -h + top_t)));
    if apron {
        let a = rect(legs_x[0], -h + top_t, legs_x[1], -h + top_t + 0.06);
        s.push(Stroke::detail(a));
    }
    s
}

fn monitor<R: Rng>(r: &mut Vary<R>) -> Vec<Stroke> {
    let (aspect, bezel, chin) = (r.range(1.2, 1.9), r.range(0.02, 0.08), r.range(1.0, 2.0));
    let (neck_h, neck_w) = (r.range(0.0, 0.25), r.range(0.05, 0.15));
    let (base_w, base_t, window) = (r.range(0.25, 0.6), r.range(0.02, 0.06), r.chance(0.3));
    let h = 1.0 / aspect;
    let bottom = -base_t - neck_h;
    let top = bottom - h;
    let mut s = vec![
        Stroke::body(rect(-base_w / 2.0, -base_t, base_w / 2.0, 0.0)),
        Stroke::body(rect(-neck_w / 2.0, bottom - 0.02, neck_w / 2.0, -base_t)),
        Stroke::body(rect(-0.5, top, 0.5, bottom)),
        Stroke::detail(rect(
            -0.5 + bezel,
            top + bezel,
            0.5 - bezel,
            bottom - bezel * chin,
        )),
    ];
    if window {
        let (x0, y0) = (-0.5 + bezel + 0.1, top + bezel + 0.08);
        s.push(Stroke::line(rect(x0, y0, x0 + 0.4, y0 + h * 0.4)));
    }
    s
}
