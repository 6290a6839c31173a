//! Ray casting of the scene's analytic primitives into depth, colour and labels, then the
//! Kinect error model.
//!
//! Two passes over rows, both parallel with rayon. Pass 1 is exact geometry: nearest hit per
//! pixel (primitives culled by their screen-space bounding rectangles), true depth, label,
//! shaded colour, incidence angle and projector visibility (a per-row scan in projector
//! coordinates). Pass 2 applies the noise model; it needs neighbouring rows of true depth for
//! the discontinuity band, hence the split. Every row of pass 2 draws from its own generator
//! seeded by (seed, frame, row), so the thread count never changes a bit of the output.

use std::sync::Mutex;

use nalgebra::Vector3;
use rand::{Rng, RngCore};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;

use crate::camera::VirtualKinect;
use crate::geometry::{self, Placed, Shape};
use crate::scene::Scene;
use crate::truth::FrameTruth;

/// One simulated Kinect frame with its ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderedFrame {
    pub width: u32,
    pub height: u32,
    /// Row-major, metres along the optical axis (z), NaN = no depth.
    pub depth_m: Vec<f32>,
    /// rgb8, row-major, 3 bytes per pixel.
    pub rgb: Vec<u8>,
    /// Label of the surface the pixel's ray truly hits (0 = nothing), also where depth is missing.
    pub labels: Vec<u16>,
    pub truth: FrameTruth,
}

impl RenderedFrame {
    /// An empty frame for [`Renderer::render_into`] to fill.
    pub fn empty() -> Self {
        RenderedFrame {
            width: 0,
            height: 0,
            depth_m: Vec::new(),
            rgb: Vec::new(),
            labels: Vec::new(),
            truth: FrameTruth {
                frame_index: 0,
                time_s: 0.0,
                base_from_camera: crate::truth::Pose { translation: [0.0; 3], rotation_xyzw: [0.0, 0.0, 0.0, 1.0] },
                mechanisms: Vec::new(),
            },
        }
    }

    /// Fraction of pixels without depth.
    pub fn missing_depth_fraction(&self) -> f64 {
        if self.depth_m.is_empty() {
            return 0.0;
        }
        self.depth_m.iter().filter(|d| d.is_nan()).count() as f64 / self.depth_m.len() as f64
    }
}

/// Direction towards the light in `base_link` (above, in front-left of the robot).
const LIGHT_IN_BASE: [f64; 3] = [-0.35, 0.4, 1.0];
const AMBIENT: f64 = 0.35;
const DIFFUSE: f64 = 0.65;
/// Hits nearer than this along z are ignored (self-intersection guard), metres.
const T_MIN: f64 = 1e-6;
const NO_HIT: u32 = u32::MAX;

/// Per-pixel products of pass 1 that pass 2 consumes.
#[derive(Debug, Default)]
struct Scratch {
    /// True depth; +inf where nothing is hit.
    true_z: Vec<f32>,
    /// |cos| of the angle between ray and surface normal.
    cos_incidence: Vec<f32>,
    /// 1 where the projector cannot see the surface.
    shadowed: Vec<u8>,
}

/// Where a primitive may appear: pixel rectangle [u0, u1) x [v0, v1) and, when the primitive
/// lies wholly in front of the camera, the convex hull of its projected bounding box (pixel
/// coordinates), which bounds each row's span more tightly.
#[derive(Debug, Clone)]
struct Rect {
    u0: usize,
    u1: usize,
    v0: usize,
    v1: usize,
    hull: Vec<[f64; 2]>,
}

/// Pixels whose centres are this close outside a hull are still tested (rounding guard).
const HULL_MARGIN_PX: f64 = 0.5;

impl Rect {
    /// Pixel columns [u0, u1) of row `v` that may see the primitive.
    #[inline]
    fn row_span(&self, v: usize) -> Option<(usize, usize)> {
        if v < self.v0 || v >= self.v1 {
            return None;
        }
        if self.hull.is_empty() {
            return Some((self.u0, self.u1));
        }
        let y = v as f64;
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let n = self.hull.len();
        for i in 0..n {
            let [x0, y0] = self.hull[i];
            let [x1, y1] = self.hull[(i + 1) % n];
            let (ya, yb) = if y0 <= y1 { (y0, y1) } else { (y1, y0) };
            if y < ya - HULL_MARGIN_PX || y > yb + HULL_MARGIN_PX {
                continue;
            }
            if yb - ya < 1e-9 {
                lo = lo.min(x0.min(x1));
                hi = hi.max(x0.max(x1));
            } else {
                let x = x0 + (x1 - x0) * ((y.clamp(ya, yb) - y0) / (y1 - y0));
                lo = lo.min(x);
                hi = hi.max(x);
            }
        }
        if lo > hi {
            return None;
        }
        let u0 = (lo - HULL_MARGIN_PX).ceil().max(self.u0 as f64) as usize;
        let u1 = ((hi + HULL_MARGIN_PX).floor() + 1.0).min(self.u1 as f64) as usize;
        (u0 < u1).then_some((u0, u1))
    }
}

/// Convex hull (counter-clockwise, Andrew's monotone chain) of a few points.
fn convex_hull(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(pts.len() * 2);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> =
            if pass == 0 { Box::new(pts.iter()) } else { Box::new(pts.iter().rev()) };
        for &p in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// Renders scenes as seen by one [`VirtualKinect`]; holds the per-pixel ray table.
#[derive(Debug)]
pub struct Renderer {
    camera: VirtualKinect,
    /// (u - cx) / fx per column: the ray through pixel (u, v) is (x[u], y[v], 1) in the camera
    /// frame, so the ray parameter of a hit is its depth z.
    ray_x: Vec<f64>,
    /// (v - cy) / fy per row.
    ray_y: Vec<f64>,
    scratch: Mutex<Vec<Scratch>>,
}

impl Renderer {
    pub fn new(camera: VirtualKinect) -> Self {
        let k = camera.intrinsics;
        let ray_x = (0..k.width).map(|u| (f64::from(u) - k.cx) / k.fx).collect();
        let ray_y = (0..k.height).map(|v| (f64::from(v) - k.cy) / k.fy).collect();
        Renderer { camera, ray_x, ray_y, scratch: Mutex::new(Vec::new()) }
    }

    pub fn camera(&self) -> &VirtualKinect {
        &self.camera
    }

    /// Deterministic: same scene, frame_index, time and seed -> bit-identical frame, whatever
    /// the thread count.
    pub fn render(&self, scene: &Scene, frame_index: u64, time_s: f64, seed: u64) -> RenderedFrame {
        let mut out = RenderedFrame::empty();
        self.render_into(scene, frame_index, time_s, seed, &mut out);
        out
    }

    /// As [`Renderer::render`], reusing `out`'s buffers.
    pub fn render_into(&self, scene: &Scene, frame_index: u64, time_s: f64, seed: u64, out: &mut RenderedFrame) {
        let k = self.camera.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        out.width = k.width;
        out.height = k.height;
        out.depth_m.resize(w * h, f32::NAN);
        out.rgb.resize(w * h * 3, 0);
        out.labels.resize(w * h, 0);
        out.truth = scene.truth(frame_index, time_s, &self.camera.base_from_camera);
        if w == 0 || h == 0 {
            return; // only reachable with intrinsics that bypassed VirtualKinect::new
        }

        let camera_from_base = self.camera.base_from_camera.inverse();
        let prims = scene.placed_in(&camera_from_base);
        let rects: Vec<Option<Rect>> = prims.iter().map(|p| self.screen_rect(p)).collect();
        let background = background_planes(&prims);
        let l = camera_from_base.rotation * Vector3::from(LIGHT_IN_BASE).normalize();

        let mut scratch = self.take_scratch();
        scratch.true_z.resize(w * h, f32::INFINITY);
        scratch.cos_incidence.resize(w * h, 0.0);
        scratch.shadowed.resize(w * h, 0);

        out.labels
            .par_chunks_mut(w)
            .zip(out.rgb.par_chunks_mut(3 * w))
            .zip(scratch.true_z.par_chunks_mut(w))
            .zip(scratch.cos_incidence.par_chunks_mut(w))
            .zip(scratch.shadowed.par_chunks_mut(w))
            .enumerate()
            .for_each_init(
                || (vec![0.0f64; w], vec![NO_HIT; w]),
                |(t_best, idx), (v, ((((labels, rgb), true_z), cos_inc), shadowed))| {
                    let row = RowOut { labels, rgb, true_z, cos_inc, shadowed };
                    self.geometry_row(v, &prims, &rects, &background, &l, t_best, idx, row);
                },
            );

        let noise = &self.camera.noise;
        let sc = &scratch;
        out.depth_m.par_chunks_mut(w).zip(out.rgb.par_chunks_mut(3 * w)).enumerate().for_each(|(v, (depth, rgb))| {
            let mut rng = row_rng(seed, frame_index, v as u64);
            self.noise_row(v, w, h, sc, noise, &mut rng, depth, rgb);
        });

        self.return_scratch(scratch);
    }

    fn take_scratch(&self) -> Scratch {
        self.scratch.lock().unwrap_or_else(|e| e.into_inner()).pop().unwrap_or_default()
    }

    fn return_scratch(&self, s: Scratch) {
        let mut pool = self.scratch.lock().unwrap_or_else(|e| e.into_inner());
        // A few buffers serve renders running at once; more would only hold memory.
        if pool.len() < 4 {
            pool.push(s);
        }
    }

    /// Conservative pixel rectangle of a primitive: its local box corners projected, or the
    /// whole image if a corner lies at or behind the camera plane; `None` if all lie behind.
    fn screen_rect(&self, p: &Placed) -> Option<Rect> {
        let k = self.camera.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let full = Rect { u0: 0, u1: w, v0: 0, v1: h, hull: Vec::new() };
        let Some(corners) = p.oriented_corners() else { return Some(full) };
        if corners.iter().all(|c| c.z <= 0.0) {
            return None;
        }
        if corners.iter().any(|c| c.z <= 1e-3) {
            return Some(full);
        }
        let projected: Vec<[f64; 2]> =
            corners.iter().map(|c| [k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy]).collect();
        let (mut u_lo, mut u_hi, mut v_lo, mut v_hi) =
            (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for &[u, v] in &projected {
            u_lo = u_lo.min(u);
            u_hi = u_hi.max(u);
            v_lo = v_lo.min(v);
            v_hi = v_hi.max(v);
        }
        // One pixel of margin; clamp into the image (casts saturate, NaN cannot occur here).
        let clamp = |x: f64, n: usize| x.clamp(0.0, n as f64) as usize;
        let r = Rect {
            u0: clamp(u_lo.floor() - 1.0, w),
            u1: clamp(u_hi.ceil() + 2.0, w),
            v0: clamp(v_lo.floor() - 1.0, h),
            v1: clamp(v_hi.ceil() + 2.0, h),
            hull: convex_hull(projected),
        };
        (r.u0 < r.u1 && r.v0 < r.v1).then_some(r)
    }

    #[expect(clippy::too_many_arguments, reason = "a ray-cast kernel over the scene's plain arrays")]
    fn geometry_row(
        &self,
        v: usize,
        prims: &[Placed],
        rects: &[Option<Rect>],
        background: &[bool],
        light: &Vector3<f64>,
        t_best: &mut [f64],
        idx: &mut [u32],
        row: RowOut<'_>,
    ) {
        let w = t_best.len();
        let y = self.ray_y[v];
        t_best.fill(f64::INFINITY);
        idx.fill(NO_HIT);
        for (i, (p, rect)) in prims.iter().zip(rects).enumerate() {
            let Some(r) = rect else { continue };
            if background[i] {
                continue;
            }
            let Some((u0, u1)) = r.row_span(v) else { continue };
            span(p, i as u32, y, &self.ray_x[u0..u1], &mut t_best[u0..u1], &mut idx[u0..u1]);
        }
        // Background planes can only be the nearest surface where no bounded primitive was hit.
        let first_background = NO_HIT - 1;
        for (i, p) in prims.iter().enumerate().filter(|(i, _)| background[*i]) {
            let o = p.local_from_f_trans;
            let r = &p.local_from_f_rot;
            for u in 0..w {
                if idx[u] < first_background && prims[idx[u] as usize].shape != Shape::Plane {
                    continue;
                }
                let d = r * Vector3::new(self.ray_x[u], y, 1.0);
                if let Some(t) = geometry::plane_hit(&o, &d, T_MIN, t_best[u]) {
                    t_best[u] = t;
                    idx[u] = i as u32;
                }
            }
        }

        for u in 0..w {
            let i = idx[u];
            if i == NO_HIT {
                row.labels[u] = 0;
                row.rgb[3 * u..3 * u + 3].fill(0);
                row.true_z[u] = f32::INFINITY;
                row.cos_inc[u] = 0.0;
                continue;
            }
            let p = &prims[i as usize];
            let t = t_best[u];
            let d = Vector3::new(self.ray_x[u], y, 1.0);
            let point = d * t;
            let mut n = p.normal(&point);
            let nd = n.dot(&d);
            if nd > 0.0 {
                n = -n; // two-sided shading: the side facing the camera
            }
            let shade = AMBIENT + DIFFUSE * n.dot(light).max(0.0);
            for c in 0..3 {
                row.rgb[3 * u + c] = to_u8(f64::from(p.color[c]) * shade * 255.0);
            }
            row.labels[u] = p.label;
            row.true_z[u] = t as f32;
            row.cos_inc[u] = (nd.abs() / d.norm()) as f32;
        }

        row.shadowed.fill(0);
        let noise = &self.camera.noise;
        if noise.projector_shadows && noise.baseline_m != 0.0 {
            projector_shadow_scan(row.true_z, row.shadowed, self.camera.intrinsics.fx * noise.baseline_m);
        }
    }

    #[expect(clippy::too_many_arguments, reason = "one row of the noise model over the frame's plain arrays")]
    fn noise_row(
        &self,
        v: usize,
        w: usize,
        h: usize,
        sc: &Scratch,
        noise: &crate::camera::NoiseModel,
        rng: &mut Pcg64Mcg,
        depth: &mut [f32],
        rgb: &mut [u8],
    ) {
        let fx = self.camera.intrinsics.fx;
        let fb = fx * noise.baseline_m.abs();
        let band = noise.edge_band_px as usize;
        let (r0, r1) = (v.saturating_sub(band), (v + band + 1).min(h));
        let row = v * w;
        let color_noise = noise.color_sigma > 0.0;
        let fb_per_step = if noise.disparity_step_px > 0.0 { fb / noise.disparity_step_px } else { 0.0 };
        // Colour noise: Irwin-Hall sum of four 16-bit uniforms per channel, scaled to unit
        // variance: Gaussian to within 0.3 in kurtosis, from one 64-bit draw and no table
        // lookups, cheaper than a ziggurat draw.
        let ih_scale = noise.color_sigma / (4.0 * (65536.0f64 * 65536.0 - 1.0) / 12.0).sqrt();
        let ih_mean = 4.0 * 32767.5;
        let grazing_on = noise.grazing_start_rad < std::f64::consts::FRAC_PI_2;
        let grazing_span = (noise.grazing_end_rad - noise.grazing_start_rad).max(1e-9);
        for u in 0..w {
            if color_noise {
                for c in &mut rgb[3 * u..3 * u + 3] {
                    let r = rng.next_u64();
                    let sum = (r & 0xFFFF) + ((r >> 16) & 0xFFFF) + ((r >> 32) & 0xFFFF) + (r >> 48);
                    *c = to_u8(f64::from(*c) + (sum as f64 - ih_mean) * ih_scale);
                }
            }
            let z = f64::from(sc.true_z[row + u]);
            if !(z.is_finite() && z >= noise.min_range_m && z <= noise.max_range_m) || sc.shadowed[row + u] != 0 {
                depth[u] = f32::NAN;
                continue;
            }
            let theta = fast_acos(f64::from(sc.cos_incidence[row + u]));
            if grazing_on && theta > noise.grazing_start_rad {
                let p_drop = (theta - noise.grazing_start_rad) / grazing_span;
                if p_drop >= 1.0 || rng.random::<f64>() < p_drop {
                    depth[u] = f32::NAN;
                    continue;
                }
            }
            if band > 0 && noise.edge_dropout_prob > 0.0 {
                let (c0, c1) = (u.saturating_sub(band), (u + band + 1).min(w));
                let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
                for r in r0..r1 {
                    for &zz in &sc.true_z[r * w + c0..r * w + c1] {
                        lo = lo.min(zz);
                        hi = hi.max(zz);
                    }
                }
                if f64::from(hi - lo) > noise.edge_jump_ratio * z && rng.random::<f64>() < noise.edge_dropout_prob {
                    depth[u] = f32::NAN;
                    continue;
                }
            }
            let sigma = noise.depth_sigma_m(z, theta);
            let mut zn = if sigma > 0.0 { z + sigma * rng.sample::<f64, _>(StandardNormal) } else { z };
            if fb_per_step > 0.0 {
                // The Kinect measures disparity in 1/8 px steps; depth is its inverse.
                let steps = round_positive(fb_per_step / zn);
                zn = if steps > 0.0 { fb_per_step / steps } else { f64::INFINITY };
            }
            if !(zn.is_finite() && zn > 0.0) {
                depth[u] = f32::NAN;
                continue;
            }
            depth[u] = if noise.quantize_mm {
                // Canonical conversion, relied on for bit-identical recordings.
                let mm = round_positive(zn * 1000.0) as i64;
                (mm as f64 / 1000.0) as f32
            } else {
                zn as f32
            };
        }
    }
}

/// Flags the infinite planes that have the camera and every bounded primitive strictly on one
/// side (the floor and the wall, normally): along any ray such a plane lies behind every bounded
/// surface, so it only needs testing where nothing else was hit.
fn background_planes(prims: &[Placed]) -> Vec<bool> {
    let boxes: Vec<_> = prims.iter().filter_map(Placed::oriented_corners).collect();
    prims
        .iter()
        .map(|p| {
            if p.shape != Shape::Plane {
                return false;
            }
            // Height above the plane in its local frame (normal = local z).
            let height = |c: &nalgebra::Point3<f64>| (p.local_from_f_rot * c.coords + p.local_from_f_trans).z;
            let camera_side = p.local_from_f_trans.z.signum();
            p.local_from_f_trans.z != 0.0 && boxes.iter().flatten().all(|c| height(c) * camera_side >= -1e-9)
        })
        .collect()
}

/// Mutable per-row outputs of pass 1.
struct RowOut<'a> {
    labels: &'a mut [u16],
    rgb: &'a mut [u8],
    true_z: &'a mut [f32],
    cos_inc: &'a mut [f32],
    shadowed: &'a mut [u8],
}

/// Intersects one primitive with a horizontal run of pixel rays, keeping the nearest hits.
/// The shape is matched once per run so each inner loop is specialised.
#[inline]
fn span(p: &Placed, id: u32, y: f64, xs: &[f64], t_best: &mut [f64], idx: &mut [u32]) {
    // Camera origin in the primitive frame; direction = col0 * x + (col1 * y + col2).
    let o = p.local_from_f_trans;
    let r = &p.local_from_f_rot;
    let cx: Vector3<f64> = r.column(0).into();
    let base: Vector3<f64> = r.column(1) * y + r.column(2);
    macro_rules! run {
        ($hit:expr) => {
            for ((x, t), i) in xs.iter().zip(t_best.iter_mut()).zip(idx.iter_mut()) {
                let d = base + cx * *x;
                if let Some(hit) = $hit(&d, *t) {
                    *t = hit;
                    *i = id;
                }
            }
        };
    }
    match p.shape {
        Shape::Plane => run!(|d: &Vector3<f64>, t_max| geometry::plane_hit(&o, d, T_MIN, t_max)),
        Shape::Cuboid { half_m } => run!(|d: &Vector3<f64>, t_max| geometry::cuboid_hit(&o, d, &half_m, T_MIN, t_max)),
        Shape::Sphere { radius_m } => {
            run!(|d: &Vector3<f64>, t_max| geometry::sphere_hit(&o, d, radius_m, T_MIN, t_max))
        }
        Shape::Cylinder { radius_m, half_length_m } => {
            run!(|d: &Vector3<f64>, t_max| geometry::cylinder_hit(&o, d, radius_m, half_length_m, T_MIN, t_max))
        }
        Shape::Torus { major_m, minor_m } => {
            run!(|d: &Vector3<f64>, t_max| geometry::torus_hit(&o, d, major_m, minor_m, T_MIN, t_max))
        }
    }
}

/// Marks pixels of one row that the IR projector cannot see. The projector sits `fb / fx`
/// metres along camera +x; a point at column u and depth z appears in the projector at
/// u_p = u - fb / z. Along a row seen by both, u_p increases with u; a pixel whose u_p is not
/// below every u_p to its right (for a projector on the right) is hidden from the projector by
/// a nearer surface: the shadow band left of near edges.
fn projector_shadow_scan(true_z: &[f32], shadowed: &mut [u8], fb: f64) {
    let w = true_z.len();
    let up = |u: usize| u as f64 - fb / f64::from(true_z[u]);
    if fb > 0.0 {
        let mut min_up = f64::INFINITY;
        for u in (0..w).rev() {
            let p = up(u);
            if p > min_up {
                shadowed[u] = 1;
            } else {
                min_up = p;
            }
        }
    } else {
        let mut max_up = f64::NEG_INFINITY;
        for (u, s) in shadowed.iter_mut().enumerate() {
            let p = up(u);
            if p < max_up {
                *s = 1;
            } else {
                max_up = p;
            }
        }
    }
}

/// Rounds to the nearest 8-bit level, saturating (and NaN to 0). Avoids `f64::round`, a libm
/// call on baseline x86-64, in a loop that runs for every colour channel of every pixel.
#[inline(always)]
fn to_u8(x: f64) -> u8 {
    (x + 0.5) as u8
}

/// Round half up for non-negative finite `x` (the only inputs here); through i64, which x86-64
/// converts in one instruction each way (u64 takes a branchy sequence).
#[inline(always)]
fn round_positive(x: f64) -> f64 {
    (x + 0.5) as i64 as f64
}

/// acos on [0, 1] within 7e-5 rad (Abramowitz & Stegun 4.4.45): plenty for noise and dropout
/// probabilities, and a fraction of libm's cost.
#[inline(always)]
fn fast_acos(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    (1.0 - x).sqrt() * (1.570_728_8 + x * (-0.212_114_4 + x * (0.074_261_0 - 0.018_729_3 * x)))
}

/// SplitMix64 finaliser: decorrelates nearby seeds.
fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The generator of one row: a function of (seed, frame, row) only.
fn row_rng(seed: u64, frame_index: u64, row: u64) -> Pcg64Mcg {
    let a = mix64(seed ^ mix64(frame_index ^ mix64(row)));
    let b = mix64(a ^ 0xD1B5_4A32_D192_ED03);
    Pcg64Mcg::new((u128::from(a) << 64) | u128::from(b))
}
