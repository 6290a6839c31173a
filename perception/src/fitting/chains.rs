//! Linking edge pixels into chains.
//!
//! Pixels are linked by m-adjacency (mixed 4/8 adjacency, Gonzalez & Woods): 4-neighbours always,
//! diagonal neighbours only when no shared 4-neighbour already links them. Plain 8-adjacency
//! turns every staircase step of a thin Canny edge into a triangle, which would look like a
//! junction. A link also needs the two pixels' 3D points within `max_gap_m`, so a rim is not
//! chained to the table behind it. Pixels with three or more links are junctions: they are left
//! out and the branches meeting there become separate chains.

use nalgebra::Vector3;

use super::{FitError, check_positive};

/// An edge pixel lifted into 3D, camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgePixel {
    pub u: u32,
    pub v: u32,
    /// The pixel's 3D point, metres; non-finite means no depth, and the pixel is dropped.
    pub point_in_camera_m: [f32; 3],
}

/// A chain of linked edge pixels, in walking order.
#[derive(Debug, Clone, PartialEq)]
pub struct EdgeChain {
    /// `[u, v]` of each pixel.
    pub pixels: Vec<[u32; 2]>,
    pub points_m: Vec<Vector3<f64>>,
    /// Index of each pixel in the `edges` slice given to [`link_edge_chains`].
    pub edge_indices: Vec<usize>,
    /// The chain is a loop (no endpoint).
    pub closed: bool,
}

impl EdgeChain {
    pub fn len(&self) -> usize {
        self.points_m.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points_m.is_empty()
    }
}

/// Parameters of [`link_edge_chains`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkParams {
    /// Largest 3D distance between linked neighbouring pixels. At 1 m a pixel spans about
    /// 2 mm, so 2 cm passes oblique surfaces but not a step onto the background.
    pub max_gap_m: f64,
    /// Chains with fewer pixels are dropped (too short to fit anything reliably).
    pub min_chain_points: usize,
}

impl Default for LinkParams {
    fn default() -> Self {
        Self { max_gap_m: 0.02, min_chain_points: 10 }
    }
}

impl LinkParams {
    pub fn validate(&self) -> Result<(), FitError> {
        check_positive("max_gap_m", self.max_gap_m)?;
        if self.min_chain_points < 2 {
            return Err(FitError::invalid("min_chain_points", format!("{} must be at least 2", self.min_chain_points)));
        }
        Ok(())
    }
}

const NONE: u32 = u32::MAX;
const FOUR: [(i64, i64); 4] = [(1, 0), (0, 1), (-1, 0), (0, -1)];
const DIAGONAL: [(i64, i64); 4] = [(1, 1), (-1, 1), (-1, -1), (1, -1)];

struct Grid<'a> {
    width: i64,
    height: i64,
    /// Edge index per pixel, NONE where there is no (usable) edge pixel.
    cells: Vec<u32>,
    edges: &'a [EdgePixel],
    max_gap2_m2: f64,
}

impl Grid<'_> {
    fn at(&self, u: i64, v: i64) -> Option<usize> {
        if u < 0 || v < 0 || u >= self.width || v >= self.height {
            return None;
        }
        let e = self.cells[(v * self.width + u) as usize];
        (e != NONE).then_some(e as usize)
    }

    fn close(&self, a: usize, b: usize) -> bool {
        let (pa, pb) = (self.edges[a].point_in_camera_m, self.edges[b].point_in_camera_m);
        let d2: f64 = (0..3).map(|k| (pa[k] as f64 - pb[k] as f64).powi(2)).sum();
        d2 <= self.max_gap2_m2
    }

    /// Linked neighbours of the pixel (u, v) holding edge `a`, in a fixed order.
    fn neighbours(&self, u: i64, v: i64, a: usize, out: &mut Vec<(i64, i64)>) {
        out.clear();
        for (du, dv) in FOUR {
            if let Some(b) = self.at(u + du, v + dv)
                && self.close(a, b)
            {
                out.push((u + du, v + dv));
            }
        }
        for (du, dv) in DIAGONAL {
            let Some(b) = self.at(u + du, v + dv) else { continue };
            if !self.close(a, b) {
                continue;
            }
            // m-adjacency: skip the diagonal when a shared 4-neighbour links both already.
            let via = [(u + du, v), (u, v + dv)]
                .iter()
                .any(|&(cu, cv)| self.at(cu, cv).is_some_and(|c| self.close(a, c) && self.close(c, b)));
            if !via {
                out.push((u + du, v + dv));
            }
        }
    }
}

/// Links edge pixels into chains; see the module documentation for the rules. Chains are
/// returned in raster order of their starting pixel (open chains first, then loops), each walked
/// from its first endpoint in raster order, so the output does not depend on the input order.
pub fn link_edge_chains(
    edges: &[EdgePixel],
    width: u32,
    height: u32,
    params: &LinkParams,
) -> Result<Vec<EdgeChain>, FitError> {
    params.validate()?;
    if width == 0 {
        return Err(FitError::invalid("width", "must be > 0"));
    }
    if height == 0 {
        return Err(FitError::invalid("height", "must be > 0"));
    }
    if edges.len() >= NONE as usize {
        return Err(FitError::invalid("edges", format!("{} edge pixels exceed the u32 index range", edges.len())));
    }
    let (w, h) = (width as i64, height as i64);
    let mut cells = vec![NONE; (w * h) as usize];
    for (i, e) in edges.iter().enumerate() {
        if e.u >= width || e.v >= height {
            return Err(FitError::invalid(
                "edges",
                format!("edges[{i}] pixel ({}, {}) outside {width}x{height}", e.u, e.v),
            ));
        }
        if !e.point_in_camera_m.iter().all(|c| c.is_finite()) {
            // No depth at this pixel: the thesis drops it.
            continue;
        }
        let cell = &mut cells[(e.v as i64 * w + e.u as i64) as usize];
        if *cell != NONE {
            return Err(FitError::invalid("edges", format!("edges[{i}] repeats pixel ({}, {})", e.u, e.v)));
        }
        *cell = i as u32;
    }
    let grid = Grid { width: w, height: h, cells, edges, max_gap2_m2: params.max_gap_m * params.max_gap_m };

    let occupied: Vec<usize> = (0..grid.cells.len()).filter(|&k| grid.cells[k] != NONE).collect();
    let mut nb = Vec::with_capacity(8);
    let mut degree = vec![0u8; grid.cells.len()];
    for &k in &occupied {
        let (u, v) = (k as i64 % w, k as i64 / w);
        grid.neighbours(u, v, grid.cells[k] as usize, &mut nb);
        degree[k] = nb.len() as u8;
    }
    let is_junction = |k: usize| degree[k] >= 3;
    // Links that survive once junction pixels are removed; every pixel then has at most two.
    let kept = |k: usize, nb: &mut Vec<(i64, i64)>| -> Vec<usize> {
        let (u, v) = (k as i64 % w, k as i64 / w);
        grid.neighbours(u, v, grid.cells[k] as usize, nb);
        nb.iter().map(|&(nu, nv)| (nv * w + nu) as usize).filter(|&q| !is_junction(q)).collect()
    };

    let mut visited = vec![false; grid.cells.len()];
    let mut chains = Vec::new();
    let mut walk = |start: usize, closed: bool, visited: &mut Vec<bool>, nb: &mut Vec<(i64, i64)>| {
        let mut chain = EdgeChain { pixels: Vec::new(), points_m: Vec::new(), edge_indices: Vec::new(), closed };
        let mut current = Some(start);
        while let Some(k) = current {
            visited[k] = true;
            let e = grid.cells[k] as usize;
            let p = edges[e].point_in_camera_m;
            chain.pixels.push([(k as i64 % w) as u32, (k as i64 / w) as u32]);
            chain.points_m.push(Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            chain.edge_indices.push(e);
            current = kept(k, nb).into_iter().find(|&q| !visited[q]);
        }
        if chain.len() >= params.min_chain_points {
            chains.push(chain);
        }
    };
    // Open chains start at endpoints (at most one kept link); loops have none and come second.
    for &k in &occupied {
        if !visited[k] && !is_junction(k) && kept(k, &mut nb).len() <= 1 {
            walk(k, false, &mut visited, &mut nb);
        }
    }
    for &k in &occupied {
        if !visited[k] && !is_junction(k) {
            walk(k, true, &mut visited, &mut nb);
        }
    }
    Ok(chains)
}
