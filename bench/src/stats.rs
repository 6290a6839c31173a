//! Timing statistics, computed the same way as `open3d_compare.py` does.

use serde::Serialize;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stats {
    pub repeats: usize,
    pub median_ms: f64,
    /// Nearest-rank 95th percentile.
    pub p95_ms: f64,
    pub min_ms: f64,
    pub mean_ms: f64,
    pub max_ms: f64,
    /// Every timed call in order, so runs split into rounds can be pooled.
    pub samples_ms: Vec<f64>,
    /// Median CPU time of all the process's threads per call (worker pools'
    /// idle spinning included); `None` where the platform has no such clock.
    pub cpu_median_ms: Option<f64>,
    pub cpu_samples_ms: Vec<f64>,
}

/// CPU time consumed so far by all threads of this process, in ms.
pub fn process_cpu_ms() -> Option<f64> {
    #[cfg(unix)]
    {
        let t = rustix::time::clock_gettime(rustix::time::ClockId::ProcessCPUTime);
        Some(t.tv_sec as f64 * 1e3 + t.tv_nsec as f64 * 1e-6)
    }
    #[cfg(not(unix))]
    {
        None
    }
}

fn sorted(v: &[f64]) -> Vec<f64> {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s
}

fn median_of_sorted(s: &[f64]) -> f64 {
    let n = s.len();
    if n % 2 == 1 { s[n / 2] } else { 0.5 * (s[n / 2 - 1] + s[n / 2]) }
}

impl Stats {
    /// `None` for an empty sample.
    pub fn from_ms(samples: &[f64]) -> Option<Self> {
        Self::with_cpu(samples, &[])
    }

    /// Wall-clock samples plus the CPU-time samples of the same calls.
    pub fn with_cpu(samples: &[f64], cpu: &[f64]) -> Option<Self> {
        if samples.is_empty() {
            return None;
        }
        let s = sorted(samples);
        let n = s.len();
        let rank = ((0.95 * n as f64).ceil() as usize).clamp(1, n);
        let c = sorted(cpu);
        Some(Self {
            repeats: n,
            median_ms: median_of_sorted(&s),
            p95_ms: s[rank - 1],
            min_ms: s[0],
            mean_ms: s.iter().sum::<f64>() / n as f64,
            max_ms: s[n - 1],
            samples_ms: samples.to_vec(),
            cpu_median_ms: (!c.is_empty()).then(|| median_of_sorted(&c)),
            cpu_samples_ms: cpu.to_vec(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_and_p95() {
        let s = Stats::from_ms(&[5.0, 1.0, 3.0, 2.0, 4.0]).expect("non-empty");
        assert_eq!(s.median_ms, 3.0);
        assert_eq!(s.p95_ms, 5.0);
        assert_eq!(s.samples_ms, vec![5.0, 1.0, 3.0, 2.0, 4.0]);
        let s = Stats::from_ms(&(1..=20).map(f64::from).collect::<Vec<_>>()).expect("non-empty");
        assert_eq!(s.median_ms, 10.5);
        assert_eq!(s.p95_ms, 19.0);
        assert!(Stats::from_ms(&[]).is_none());
    }

    #[test]
    fn cpu_clock_advances() {
        let Some(a) = process_cpu_ms() else { return };
        let mut x = 0u64;
        for i in 0..5_000_000u64 {
            x = std::hint::black_box(x.wrapping_add(i * i));
        }
        let b = process_cpu_ms().unwrap_or(a);
        assert!(b > a, "{a} -> {b} ({x})");
    }
}
