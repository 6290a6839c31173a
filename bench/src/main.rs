//! `surrogate-bench`: export the benchmark inputs for the Open3D side, or
//! time every kernel on the CPU and/or GPU backend and print JSON.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use serde_json::{Value, json};
use surrogate_bench::export;
use surrogate_bench::inputs::{DEFAULT_SEED, Inputs};
use surrogate_bench::params::BenchParams;
use surrogate_bench::suite::{RunConfig, run_suite};
use surrogate_compute::{BackendChoice, Engine};

#[derive(Debug, Parser)]
#[command(version, about = "Benchmarks of Surrogate's compute kernels")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Backend {
    Cpu,
    Gpu,
    Both,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Write the inputs (raw little-endian f32 .bin + meta.json) to DIR.
    Export {
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = DEFAULT_SEED)]
        seed: u64,
        /// The real organised cloud (default: tests/data/clouds or shared data).
        #[arg(long)]
        pcd: Option<PathBuf>,
    },
    /// Time every kernel and print the results as JSON.
    Run {
        #[arg(long, value_enum, default_value = "cpu")]
        backend: Backend,
        #[arg(long, default_value_t = 15)]
        repeats: usize,
        /// Timed repeats on the GPU (lavapipe is slow); default: --repeats.
        #[arg(long)]
        gpu_repeats: Option<usize>,
        #[arg(long, default_value_t = 1)]
        warmup: usize,
        /// Only kernels whose name starts with one of these (e.g. voxel,icp/converge).
        #[arg(long, value_delimiter = ',')]
        only: Vec<String>,
        /// Also write the JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Read inputs and parameters written by `export` instead of
        /// generating them (guarantees the same bytes as the Open3D side).
        #[arg(long)]
        inputs: Option<PathBuf>,
        #[arg(long, default_value_t = DEFAULT_SEED)]
        seed: u64,
        #[arg(long)]
        pcd: Option<PathBuf>,
    },
    /// Stage-by-stage timings of the CPU backend's voxel, ICP and RANSAC
    /// kernels (where the time goes), as JSON.
    Profile {
        #[arg(long, default_value_t = 11)]
        repeats: usize,
        #[arg(long)]
        inputs: Option<PathBuf>,
        #[arg(long, default_value_t = DEFAULT_SEED)]
        seed: u64,
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

fn input_summary(inputs: &Inputs) -> Value {
    json!({
        "seed": inputs.seed,
        "depth": [inputs.depth.width, inputs.depth.height],
        "synthetic_points": inputs.synthetic_points.len(),
        "table_scene_points": inputs.table_scene.as_ref().map(|c| c.points.len()),
        "table_scene_source": inputs.table_scene.as_ref().map(|c| c.path.display().to_string()),
        "table_scene_missing": inputs.table_scene_missing,
        "icp_source_points": inputs.icp.source.len(),
        "icp_target_points": inputs.icp.target.len(),
        "icp_target_normals": "computed once before timing (not timed), shared with Open3D",
    })
}

/// The machine may be shared (other builds): record how busy it was.
fn loadavg() -> Option<String> {
    std::fs::read_to_string("/proc/loadavg").ok().map(|s| s.trim().to_string())
}

fn gpu_section(inputs: &Inputs, params: &BenchParams, cfg: &RunConfig) -> Value {
    match Engine::new(BackendChoice::Gpu) {
        Ok(engine) => run_suite(&engine, inputs, params, cfg),
        Err(e) => json!({ "skipped": e.to_string() }),
    }
}

fn load(inputs: Option<&PathBuf>, seed: u64, pcd: Option<&PathBuf>) -> Result<(Inputs, BenchParams)> {
    match inputs {
        Some(dir) => export::import(dir).with_context(|| format!("loading inputs from {}", dir.display())),
        None => Ok((Inputs::generate(seed, pcd.map(PathBuf::as_path))?, BenchParams::default())),
    }
}

fn emit(value: &Value, json: Option<&PathBuf>) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    if let Some(path) = json {
        std::fs::write(path, &text).with_context(|| format!("writing {}", path.display()))?;
    }
    println!("{text}");
    Ok(())
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Export { out, seed, pcd } => {
            let inputs = Inputs::generate(seed, pcd.as_deref())?;
            let meta = export::export(&inputs, &BenchParams::default(), &out)?;
            eprintln!("wrote inputs to {}", out.display());
            println!("{}", serde_json::to_string_pretty(&meta)?);
        }
        Cmd::Run { backend, repeats, gpu_repeats, warmup, only, json, inputs, seed, pcd } => {
            let (inputs, params) = load(inputs.as_ref(), seed, pcd.as_ref())?;
            let cfg = RunConfig { warmup, repeats, only };
            let mut out = json!({
                "tool": "surrogate",
                "version": env!("CARGO_PKG_VERSION"),
                "threads": rayon::current_num_threads(),
                "cpus": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
                "inputs": input_summary(&inputs),
                "params": params,
                "loadavg_start": loadavg(),
            });
            if matches!(backend, Backend::Cpu | Backend::Both) {
                eprintln!("cpu backend:");
                out["cpu"] = run_suite(&Engine::cpu(), &inputs, &params, &cfg);
            }
            if matches!(backend, Backend::Gpu | Backend::Both) {
                eprintln!("gpu backend:");
                let g = RunConfig { repeats: gpu_repeats.unwrap_or(repeats), ..cfg.clone() };
                out["gpu"] = gpu_section(&inputs, &params, &g);
            }
            out["loadavg_end"] = json!(loadavg());
            emit(&out, json.as_ref())?;
        }
        Cmd::Profile { repeats, inputs, seed, json } => {
            let (inputs, params) = load(inputs.as_ref(), seed, None)?;
            emit(&surrogate_bench::profile::profile(&inputs, &params, repeats), json.as_ref())?;
        }
    }
    Ok(())
}
