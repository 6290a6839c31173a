//! Splitting one plane's cluster into regions of one colour, by statistical region merging.
//!
//! Two parts that lie in one plane and touch (an open flap standing over the box wall below
//! it, a label on a face) are one connected cluster, and no test between two neighbouring
//! pixels can part them when their colours differ by less than the camera's noise between
//! two pixels: somewhere along a long seam a pair always passes. Region means carry far less
//! noise, so regions are grown pixel pair by pixel pair, smallest colour step first, and two
//! regions join only while their mean colours agree within what noise and a small shading
//! tolerance allow (after Nock and Nielsen, "Statistical region merging", PAMI 2004, with
//! the noise measured in the cluster instead of the paper's fixed bound).

/// Mean colours of two regions of one material on one flat face under one light differ by
/// at most this fraction of their brightness (shading gradients of a real light, the
/// sensor's vignetting), beyond noise.
pub const SHADING_TOLERANCE: f64 = 0.04;
/// Region means agree when they differ by at most this many standard errors of their
/// difference (per channel).
pub const NOISE_Z: f64 = 3.0;
/// Two faces' mean colours this far apart in hue are two materials.
pub const FACE_MIN_HUE_DIFFERENCE_RAD: f64 = 1.5 * std::f64::consts::PI / 180.0;

/// What the split asks of a region's geometry (pixel indices into the frame).
pub trait FaceTests {
    /// Whether the region is one flat face.
    fn is_face(&self, region: &[u32]) -> bool;
    /// Whether two neighbouring flat faces are turned apart across a concave seam: two
    /// parts of one material (an open flap over the box wall below it, painted alike).
    fn turned_apart(&self, a: &[u32], b: &[u32]) -> bool;
}
/// A cluster's colour spread (per channel) up to this many times the pixel noise counts as
/// one colour.
pub const UNIFORM_SPREAD_RATIO: f64 = 1.25;

/// The regions of `cluster` (indices into a `width`-wide organised frame, ascending) with
/// one colour each, given the frame's `rgb`. Regions of fewer than `min_points` pixels (the
/// blurred pixels along a seam, a silhouette's mixed pixels) join the neighbouring region
/// they step into most smoothly, so every pixel of the cluster lands in one region. Only
/// flat faces stand apart ([`FaceTests`]), and only from a face of another hue or one
/// turned away across a concave seam; the others join their smoothest neighbour (a curved
/// part's shading bands, a shadow across a face). Returns the cluster
/// whole when it is one colour or fewer than two faces remain. Each region's indices are
/// ascending.
pub fn split_by_colour(
    width: usize,
    rgb: &[u8],
    cluster: &[u32],
    min_points: usize,
    gap_px: usize,
    scratch: &mut [u32],
    faces: &impl FaceTests,
) -> Vec<Vec<u32>> {
    if cluster.len() < 2 * min_points.max(1) || looks_uniform(rgb, cluster) {
        return vec![cluster.to_vec()];
    }
    // Local ids by pixel, in the caller's scratch (all `u32::MAX`, and left so).
    for (a, &i) in cluster.iter().enumerate() {
        scratch[i as usize] = a as u32;
    }
    let out = split(width, rgb, cluster, min_points, gap_px, scratch, faces);
    for &i in cluster {
        scratch[i as usize] = u32::MAX;
    }
    out
}

/// A cluster whose colour spreads no more than the noise between neighbouring pixels allows
/// is one colour: most clusters (the table, the panel, one part's face), which then skip the
/// region merging.
fn looks_uniform(rgb: &[u8], cluster: &[u32]) -> bool {
    let mut sum = [0.0f64; 3];
    let mut sum2 = [0.0f64; 3];
    let mut step_hist = [[0u32; 256]; 3];
    let mut steps = 0u32;
    for (a, &i) in cluster.iter().enumerate() {
        let o = 3 * i as usize;
        for c in 0..3 {
            let x = f64::from(rgb[o + c]);
            sum[c] += x;
            sum2[c] += x * x;
        }
        // Row neighbours are consecutive in the ascending cluster.
        if cluster.get(a + 1) == Some(&(i + 1)) {
            for c in 0..3 {
                step_hist[c][rgb[o + c].abs_diff(rgb[o + 3 + c]) as usize] += 1;
            }
            steps += 1;
        }
    }
    if steps < 16 {
        return false;
    }
    let n = cluster.len() as f64;
    (0..3).all(|c| {
        let sigma = median_of(&step_hist[c], steps) / (0.6745 * std::f64::consts::SQRT_2);
        let var = (sum2[c] / n - (sum[c] / n).powi(2)).max(0.0);
        var.sqrt() <= UNIFORM_SPREAD_RATIO * sigma.max(0.5)
    })
}

/// The median of a histogram of `total` counts, as the bin index.
fn median_of(hist: &[u32; 256], total: u32) -> f64 {
    let half = total.div_ceil(2);
    let mut seen = 0;
    hist.iter()
        .position(|&h| {
            seen += h;
            seen >= half
        })
        .unwrap_or(0) as f64
}

fn split(
    width: usize,
    rgb: &[u8],
    cluster: &[u32],
    min_points: usize,
    gap_px: usize,
    scratch: &[u32],
    faces: &impl FaceTests,
) -> Vec<Vec<u32>> {
    let n = cluster.len();
    let local = |i: u32| scratch.get(i as usize).copied().filter(|&a| a != u32::MAX).map(|a| a as usize);
    let colour = |i: u32| {
        let o = 3 * i as usize;
        [rgb[o], rgb[o + 1], rgb[o + 2]]
    };
    // Pairs of neighbours inside the cluster, bucketed by their largest channel step (a
    // counting sort: steps are 0..=255): 4-neighbours, and where a pixel lacks one (at a
    // dropped pixel or the outline) every pixel within `gap_px`, as the cluster was linked.
    let height = cluster.last().map_or(0, |&l| l as usize / width + 1);
    let mut buckets: Vec<Vec<(u32, u32)>> = vec![Vec::new(); 256];
    let mut step_hist = [[0u32; 256]; 3];
    let mut push = |a: usize, i: u32, b: usize, j: u32, buckets: &mut Vec<Vec<(u32, u32)>>| {
        let (ca, cb) = (colour(i), colour(j));
        let mut step = 0u8;
        for c in 0..3 {
            let d = ca[c].abs_diff(cb[c]);
            step_hist[c][d as usize] += 1;
            step = step.max(d);
        }
        buckets[step as usize].push((a as u32, b as u32));
    };
    for (a, &i) in cluster.iter().enumerate() {
        let (u, v) = (i as usize % width, i as usize / width);
        let left = (u > 0).then(|| i - 1).and_then(local);
        let up = (v > 0).then(|| i - width as u32).and_then(local);
        let right = (u + 1 < width).then(|| i + 1).and_then(local);
        let down = local(i + width as u32);
        if left.is_some() && up.is_some() && right.is_some() && down.is_some() {
            for (j, b) in [(i + 1, right), (i + width as u32, down)] {
                if let Some(b) = b {
                    push(a, i, b, j, &mut buckets);
                }
            }
            continue;
        }
        for vv in v..=(v + gap_px).min(height.saturating_sub(1)) {
            for uu in u.saturating_sub(gap_px)..=(u + gap_px).min(width - 1) {
                let j = (vv * width + uu) as u32;
                if j <= i {
                    continue;
                }
                if let Some(b) = local(j) {
                    push(a, i, b, j, &mut buckets);
                }
            }
        }
    }
    let pairs: usize = buckets.iter().map(Vec::len).sum();
    if pairs == 0 {
        return vec![cluster.to_vec()];
    }
    // Per-channel pixel noise from the median step between neighbours: robust to the few
    // pairs that straddle a seam. For two pixels with noise sigma, |step| has median
    // 0.6745 * sqrt(2) * sigma. Quantisation to whole levels keeps it at least 0.5.
    let sigma: [f64; 3] = std::array::from_fn(|c| {
        (median_of(&step_hist[c], pairs as u32) / (0.6745 * std::f64::consts::SQRT_2)).max(0.5)
    });

    let mut parent: Vec<u32> = (0..n as u32).collect();
    let mut size = vec![1u32; n];
    let mut sum: Vec<[f64; 3]> = cluster.iter().map(|&i| colour(i).map(f64::from)).collect();
    fn root(parent: &mut [u32], mut a: u32) -> u32 {
        while parent[a as usize] != a {
            parent[a as usize] = parent[parent[a as usize] as usize];
            a = parent[a as usize];
        }
        a
    }
    let join = |parent: &mut [u32], size: &mut [u32], sum: &mut [[f64; 3]], ra: u32, rb: u32| {
        let (big, small) = if size[ra as usize] >= size[rb as usize] { (ra, rb) } else { (rb, ra) };
        parent[small as usize] = big;
        size[big as usize] += size[small as usize];
        let s = sum[small as usize];
        for c in 0..3 {
            sum[big as usize][c] += s[c];
        }
    };
    let agree = |size: &[u32], sum: &[[f64; 3]], ra: u32, rb: u32| {
        let (na, nb) = (f64::from(size[ra as usize]), f64::from(size[rb as usize]));
        let (ma, mb) = (sum[ra as usize].map(|s| s / na), sum[rb as usize].map(|s| s / nb));
        let brightness = (ma[0] + ma[1] + ma[2]).max(mb[0] + mb[1] + mb[2]) / 3.0;
        (0..3).all(|c| {
            let tol = SHADING_TOLERANCE * brightness + NOISE_Z * sigma[c] * (1.0 / na + 1.0 / nb).sqrt();
            (ma[c] - mb[c]).abs() <= tol
        })
    };
    for bucket in &buckets {
        for &(a, b) in bucket {
            let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
            if ra != rb && agree(&size, &sum, ra, rb) {
                join(&mut parent, &mut size, &mut sum, ra, rb);
            }
        }
    }
    // Small regions join a neighbour, smoothest step first.
    let min = min_points.max(1) as u32;
    for bucket in &buckets {
        for &(a, b) in bucket {
            let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
            if ra != rb && (size[ra as usize] < min || size[rb as usize] < min) {
                join(&mut parent, &mut size, &mut sum, ra, rb);
            }
        }
    }
    if (0..n as u32).filter(|&a| parent[a as usize] == a && size[a as usize] >= min).count() < 2 {
        return vec![cluster.to_vec()];
    }
    // Only flat faces stand apart (a curved part's shading bands, a plate's thin edge faces
    // and the blurred strip along a seam are not): every other region joins the neighbour
    // it meets most smoothly, boundaries taken by their median step.
    let mut boundary: std::collections::BTreeMap<(u32, u32), Vec<u8>> = std::collections::BTreeMap::new();
    for (step, bucket) in buckets.iter().enumerate() {
        for &(a, b) in bucket {
            let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
            if ra != rb {
                boundary.entry((ra.min(rb), ra.max(rb))).or_default().push(step as u8);
            }
        }
    }
    // Steps were pushed in ascending order, so the middle one is the median.
    let mut seams: Vec<(u8, u32, u32)> =
        boundary.into_iter().map(|((ra, rb), steps)| (steps[steps.len() / 2], ra, rb)).collect();
    seams.sort_unstable();
    let mut members: std::collections::HashMap<u32, Vec<u32>> = std::collections::HashMap::new();
    for (a, &i) in cluster.iter().enumerate() {
        members.entry(root(&mut parent, a as u32)).or_default().push(i);
    }
    let mut face: std::collections::HashMap<u32, bool> =
        members.iter().map(|(&r, m)| (r, m.len() >= min_points && faces.is_face(m))).collect();
    if face.values().filter(|&&f| f).count() < 2 {
        return vec![cluster.to_vec()];
    }
    // Two faces stay apart when they differ in hue (two materials) or are turned apart
    // across a concave seam (two parts of one material, lit differently). Brightness alone
    // is no reason: a shadow across a face only darkens it, and a curved part's bands meet
    // convexly.
    let hue_differs = |sum: &[[f64; 3]], ra: u32, rb: u32| {
        let (a, b) = (sum[ra as usize], sum[rb as usize]);
        let dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let norm = |m: &[f64; 3]| (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
        dot < FACE_MIN_HUE_DIFFERENCE_RAD.cos() * norm(&a) * norm(&b)
    };
    loop {
        let mut joined = false;
        for &(_, ra, rb) in &seams {
            let (ra, rb) = (root(&mut parent, ra), root(&mut parent, rb));
            if ra == rb {
                continue;
            }
            let (fa, fb) = (face[&ra], face[&rb]);
            if fa && fb && (hue_differs(&sum, ra, rb) || faces.turned_apart(&members[&ra], &members[&rb])) {
                continue;
            }
            join(&mut parent, &mut size, &mut sum, ra, rb);
            let (kept, gone) = if root(&mut parent, ra) == ra { (ra, rb) } else { (rb, ra) };
            let moved = members.remove(&gone).unwrap_or_default();
            members.entry(kept).or_default().extend(moved);
            face.insert(kept, fa || fb);
            joined = true;
        }
        if !joined {
            break;
        }
    }
    let mut id_of_root = vec![u32::MAX; n];
    let mut region_of = vec![u32::MAX; n];
    let mut regions = 0u32;
    for (a, region) in region_of.iter_mut().enumerate() {
        let r = root(&mut parent, a as u32) as usize;
        if size[r] >= min {
            if id_of_root[r] == u32::MAX {
                id_of_root[r] = regions;
                regions += 1;
            }
            *region = id_of_root[r];
        }
    }
    if regions <= 1 {
        return vec![cluster.to_vec()];
    }
    // A pixel linked to the rest only across a dropped pixel has no 4-neighbour in the
    // cluster: it goes to the region of its nearest pixel (within `gap_px`, as the cluster was
    // linked), else to the first region.
    for a in 0..n {
        if region_of[a] != u32::MAX {
            continue;
        }
        let i = cluster[a] as usize;
        let (u, v) = ((i % width) as i64, (i / width) as i64);
        let mut best: Option<(i64, u32)> = None;
        let g = gap_px as i64;
        for dv in -g..=g {
            for du in -g..=g {
                let (uu, vv) = (u + du, v + dv);
                if uu < 0 || vv < 0 || uu >= width as i64 || vv as usize >= height {
                    continue;
                }
                let Some(b) = local((vv as usize * width + uu as usize) as u32) else { continue };
                let d = du.abs().max(dv.abs());
                if region_of[b] != u32::MAX && best.is_none_or(|x| d < x.0) {
                    best = Some((d, region_of[b]));
                }
            }
        }
        region_of[a] = best.map_or(0, |b| b.1);
    }
    let mut out: Vec<Vec<u32>> = vec![Vec::new(); regions as usize];
    for (a, &i) in cluster.iter().enumerate() {
        out[region_of[a] as usize].push(i);
    }
    out
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    use rand_pcg::Pcg64;

    use super::split_by_colour;

    const W: usize = 60;
    const H: usize = 40;

    /// An image whose pixel (u, v) has `colour(u, v)` plus Gaussian noise of 2 levels.
    fn image(seed: u64, colour: impl Fn(usize, usize) -> [f64; 3]) -> Vec<u8> {
        let mut rng = Pcg64::seed_from_u64(seed);
        let noise = Normal::new(0.0, 2.0).expect("sigma");
        let mut rgb = Vec::with_capacity(3 * W * H);
        for v in 0..H {
            for u in 0..W {
                for c in colour(u, v) {
                    rgb.push((c + noise.sample(&mut rng)).round().clamp(0.0, 255.0) as u8);
                }
            }
        }
        rgb
    }

    /// The test's geometry: which regions are faces, and a row from which the faces below
    /// are turned away (none: all in one plane).
    struct Faces<F: Fn(&[u32]) -> bool> {
        face: F,
        turned_from_row: Option<usize>,
    }

    impl<F: Fn(&[u32]) -> bool> super::FaceTests for Faces<F> {
        fn is_face(&self, r: &[u32]) -> bool {
            (self.face)(r)
        }
        fn turned_apart(&self, a: &[u32], b: &[u32]) -> bool {
            let below = |r: &[u32], row: usize| 2 * r.iter().filter(|&&i| i as usize / W >= row).count() > r.len();
            self.turned_from_row.is_some_and(|row| below(a, row) != below(b, row))
        }
    }

    fn flat(face: bool) -> Faces<impl Fn(&[u32]) -> bool> {
        Faces { face: move |_: &[u32]| face, turned_from_row: None }
    }

    fn all() -> Vec<u32> {
        (0..(W * H) as u32).collect()
    }

    fn split(rgb: &[u8], face: bool) -> Vec<Vec<u32>> {
        let mut scratch = vec![u32::MAX; W * H];
        let out = split_by_colour(W, rgb, &all(), 50, 2, &mut scratch, &flat(face));
        assert!(scratch.iter().all(|&s| s == u32::MAX), "the scratch comes back clean");
        let mut every: Vec<u32> = out.iter().flatten().copied().collect();
        every.sort_unstable();
        assert_eq!(every, all(), "every pixel lands in exactly one region");
        out
    }

    /// The open flap over the box wall: hues 5 degrees apart, equal brightness. No pixel
    /// pair test at that difference parts them; the region means do.
    const FLAP: [f64; 3] = [94.0, 69.0, 50.0];
    const WALL: [f64; 3] = [92.0, 64.0, 37.0];

    #[test]
    fn two_colours_in_one_plane_come_apart_along_their_seam() {
        let rgb = image(1, |_, v| if v < 25 { FLAP } else { WALL });
        let out = split(&rgb, true);
        assert_eq!(out.len(), 2, "{:?}", out.iter().map(Vec::len).collect::<Vec<_>>());
        let top = out.iter().find(|r| r.contains(&0)).expect("the top region");
        let wrong = top.iter().filter(|&&i| i as usize / W >= 25).count()
            + (0..(25 * W) as u32).filter(|i| !top.contains(i)).count();
        assert!(wrong <= W / 2, "{wrong} pixels on the wrong side");
    }

    #[test]
    fn a_bright_strip_along_the_seam_joins_one_side() {
        // The wall's top edge, lit from above, between the flap and the wall.
        let rgb = image(2, |_, v| match v {
            0..25 => FLAP,
            25 => [159.0, 111.0, 64.0],
            _ => WALL,
        });
        // The strip's 60 pixels are over the crumb size, but its normals (a face seen edge on)
        // are not a flat face's.
        let mut scratch = vec![u32::MAX; W * H];
        let faces = Faces { face: |r: &[u32]| r.len() > W, turned_from_row: None };
        let out = split_by_colour(W, &rgb, &all(), 50, 2, &mut scratch, &faces);
        assert_eq!(out.len(), 2, "{:?}", out.iter().map(Vec::len).collect::<Vec<_>>());
        assert_eq!(out.iter().map(Vec::len).sum::<usize>(), W * H);
    }

    #[test]
    fn one_colour_and_a_gentle_shading_gradient_stay_whole() {
        let uniform = image(3, |_, _| FLAP);
        assert_eq!(split(&uniform, true).len(), 1);
        // 3% brighter from left to right, as a lamp's falloff across a face.
        let shaded = image(4, |u, _| FLAP.map(|c| c * (1.0 + 0.03 * u as f64 / W as f64)));
        assert_eq!(split(&shaded, true).len(), 1);
    }

    #[test]
    fn a_shadow_across_a_face_does_not_cut_it_but_a_face_turned_away_does() {
        // Rows 20..28 at half brightness, same hue: one face in a shadow.
        let rgb = image(7, |_, v| if (20..28).contains(&v) { FLAP.map(|c| c * 0.5) } else { FLAP });
        assert_eq!(split(&rgb, true).len(), 1);
        // The same brightness step where the lower rows are turned away across a concave
        // seam: two faces.
        let rgb = image(8, |_, v| if v < 25 { FLAP } else { FLAP.map(|c| c * 0.8) });
        let mut scratch = vec![u32::MAX; W * H];
        let turned = Faces { face: |_: &[u32]| true, turned_from_row: Some(25) };
        assert_eq!(split_by_colour(W, &rgb, &all(), 50, 2, &mut scratch, &turned).len(), 2);
    }

    #[test]
    fn regions_that_are_not_flat_faces_stay_together() {
        let rgb = image(5, |_, v| if v < 25 { FLAP } else { WALL });
        assert_eq!(split(&rgb, false).len(), 1);
    }

    #[test]
    fn a_region_reached_only_across_dropped_pixels_keeps_every_pixel() {
        // A column of missing pixels: the cluster is linked across it (gap 2).
        let rgb = image(6, |_, v| if v < 25 { FLAP } else { WALL });
        let cluster: Vec<u32> = all().into_iter().filter(|&i| i as usize % W != 30).collect();
        let mut scratch = vec![u32::MAX; W * H];
        let out = split_by_colour(W, &rgb, &cluster, 50, 2, &mut scratch, &flat(true));
        assert_eq!(out.len(), 2);
        assert_eq!(out.iter().map(Vec::len).sum::<usize>(), cluster.len());
    }
}
