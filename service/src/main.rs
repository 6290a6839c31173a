//! `surrogate`: run the gRPC service (`serve`), or render the simulated busy
//! box (`sim serve` live, `sim record` to a TUM-layout folder, `sim scene`
//! to describe it).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::{Args, Parser, Subcommand, ValueEnum};
use surrogate_compute::BackendChoice;
use surrogate_service::frames::DEFAULT_RING_CAPACITY;
use surrogate_service::server::{self, ServerConfig};
use surrogate_service::sources::SourceConfig;
use surrogate_service::sources::replay::ReplayConfig;
use surrogate_service::sources::sim::SimConfig;
use surrogate_sim::{NoiseModel, Script};

// jemalloc keeps the large per-call buffers (a frame's normals, the segmentation's per-pixel
// scratch) for the next call, where glibc's malloc gives them back to the kernel and faults
// them in again.
#[cfg(not(target_env = "msvc"))]
#[global_allocator]
static GLOBAL: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

#[derive(Debug, Parser)]
#[command(name = "surrogate", version, about = "Surrogate gRPC service and simulated busy box")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Serve surrogate.v1 (perception, frames, simulator), grpc.health.v1 and reflection.
    Serve {
        #[command(flatten)]
        serve: ServeArgs,
        /// Frame source: sim (the simulated busy box), push (a robot pushes
        /// frames), replay:PATH (a .pcd or .ply file, or a TUM RGB-D folder), none.
        #[arg(long, default_value = "sim")]
        source: String,
        #[command(flatten)]
        sim: SimArgs,
        #[command(flatten)]
        replay: ReplayArgs,
    },
    /// The simulated busy box: serve it live, record it, or describe it.
    Sim {
        #[command(subcommand)]
        command: SimCommand,
    },
}

#[derive(Debug, Subcommand)]
enum SimCommand {
    /// Serve the simulated busy box live (same as `serve --source sim`).
    Serve {
        #[command(flatten)]
        serve: ServeArgs,
        #[command(flatten)]
        sim: SimArgs,
    },
    /// Render frames into a TUM RGB-D folder with labels and ground truth.
    Record {
        /// Folder to create (must not exist or be empty).
        #[arg(long)]
        out: PathBuf,
        /// Frames to render.
        #[arg(long, default_value_t = 90)]
        frames: u64,
        #[command(flatten)]
        sim: SimArgs,
    },
    /// Print the scene (mechanisms, joints, labels, camera) as JSON.
    Scene {
        #[command(flatten)]
        sim: SimArgs,
    },
}

#[derive(Debug, Args)]
struct ServeArgs {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:50051")]
    addr: SocketAddr,
    /// Compute backend: auto (GPU if any, else CPU), gpu (or fail), cpu.
    #[arg(long, default_value = "auto", value_parser = parse_backend)]
    backend: BackendChoice,
    /// Largest request/response message, in MiB.
    #[arg(long, default_value_t = (server::DEFAULT_MAX_MESSAGE_BYTES >> 20) as u64)]
    max_message_mib: u64,
    /// Server-side deadline of every call, in seconds.
    #[arg(long, default_value_t = server::DEFAULT_REQUEST_TIMEOUT.as_secs())]
    request_timeout_secs: u64,
    /// Frames kept for GetFrame and tracking.
    #[arg(long, default_value_t = DEFAULT_RING_CAPACITY)]
    ring_frames: usize,
    /// Append-only journal of the shared world model: a restarted service resumes the task
    /// from it (with the robot stopped until the supervisor confirms). Default: memory only.
    #[arg(long, value_name = "PATH")]
    journal: Option<std::path::PathBuf>,
    /// The planner service the supervised tasks plan and move through, e.g.
    /// http://127.0.0.1:50061 (`surrogate-planner`). Without it a task stops before grasps.
    #[arg(long, value_name = "URL")]
    planner: Option<String>,
    /// The built browser GUI to serve at / (`bash clients/web/build.sh`). Default:
    /// clients/web/dist in the working directory or in the source tree.
    #[arg(long, value_name = "DIR")]
    gui_dir: Option<std::path::PathBuf>,
}

/// The GUI folder: the one given, else clients/web/dist here or in the source tree.
fn gui_dir(given: Option<&std::path::Path>) -> Option<std::path::PathBuf> {
    if let Some(d) = given {
        return Some(d.to_path_buf());
    }
    let here = std::path::PathBuf::from("clients/web/dist");
    let source = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../clients/web/dist");
    [here, source].into_iter().find(|d| d.join("index.html").is_file())
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum NoiseChoice {
    /// Kinect error model (noise, quantisation, missing depth).
    Kinect,
    /// Exact depth, no colour noise.
    Off,
}

#[derive(Debug, Args)]
struct SimArgs {
    /// Seed of the depth and colour noise (and of the layout with --random-layout).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// A random but valid layout from the seed instead of the default one.
    #[arg(long)]
    random_layout: bool,
    /// The busy box laid out for the PR2's right arm and the supervised tasks (the robot
    /// closer and to the left, torso 0.3 m, head tilt 0.9 rad; run the planner with
    /// `--torso-m 0.3 --head-tilt-rad 0.9 --start tucked`).
    #[arg(long)]
    tasks_layout: bool,
    /// Frames per second (simulated time advances 1/rate per frame).
    #[arg(long, default_value_t = 15.0)]
    rate_hz: f64,
    /// Joint animation from t = 0, e.g. "lever=linear:0:0.5:1.0,drawer=sine:0.1:0.05:2"
    /// (NAME=hold:V | linear:FROM:TO:DURATION_S[:START_S] | sine:CENTER:AMPLITUDE:PERIOD_S).
    #[arg(long)]
    animate: Option<String>,
    /// Depth and colour error model.
    #[arg(long, value_enum, default_value = "kinect")]
    noise: NoiseChoice,
}

#[derive(Debug, Args)]
struct ReplayArgs {
    /// Playback speed of a replayed sequence (1 = as recorded).
    #[arg(long, default_value_t = 1.0)]
    replay_speed: f64,
    /// Start a replayed sequence again after its last frame.
    #[arg(long)]
    replay_loop: bool,
    /// Depth units per metre of a plain TUM folder: 5000 (TUM) or 1000 (mm).
    #[arg(long, default_value_t = 5000.0)]
    depth_units_per_metre: f64,
}

fn parse_backend(s: &str) -> Result<BackendChoice, String> {
    s.parse()
}

impl SimArgs {
    fn config(&self) -> anyhow::Result<SimConfig> {
        let script = match &self.animate {
            None => Script::default(),
            Some(s) => s.parse::<Script>().map_err(|e| anyhow::anyhow!("--animate {s:?}: {e}"))?,
        };
        Ok(SimConfig {
            seed: self.seed,
            random_layout: self.random_layout,
            tasks_layout: self.tasks_layout,
            rate_hz: self.rate_hz,
            noise: match self.noise {
                NoiseChoice::Kinect => NoiseModel::kinect(),
                NoiseChoice::Off => NoiseModel::off(),
            },
            script,
        })
    }
}

/// Errors print as one readable chain (no backtrace) and exit with 1.
fn main() -> std::process::ExitCode {
    match real_main() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("surrogate: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn serve(args: ServeArgs, source: SourceConfig) -> anyhow::Result<()> {
    let max_message_bytes = usize::try_from(args.max_message_mib.saturating_mul(1 << 20))
        .map_err(|_| anyhow::anyhow!("--max-message-mib {} is too large", args.max_message_mib))?;
    if max_message_bytes == 0 || args.request_timeout_secs == 0 {
        anyhow::bail!("--max-message-mib and --request-timeout-secs must be > 0");
    }
    if args.ring_frames == 0 || args.ring_frames > 1024 {
        anyhow::bail!("--ring-frames {} must be in 1..=1024", args.ring_frames);
    }
    let config = ServerConfig {
        addr: args.addr,
        backend: args.backend,
        max_message_bytes,
        request_timeout: Duration::from_secs(args.request_timeout_secs),
        source,
        ring_capacity: args.ring_frames,
        session_journal: args.journal.clone(),
        planner: args.planner.clone(),
        gui_dir: gui_dir(args.gui_dir.as_deref()),
        ..ServerConfig::default()
    };
    tokio::runtime::Builder::new_multi_thread().enable_all().build()?.block_on(server::run(config))
}

fn real_main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Serve { serve: args, source, sim, replay } => {
            let source = match SourceConfig::parse(&source).map_err(anyhow::Error::msg)? {
                SourceConfig::Sim(_) => SourceConfig::Sim(sim.config()?),
                SourceConfig::Replay(r) => SourceConfig::Replay(ReplayConfig {
                    speed: replay.replay_speed,
                    looped: replay.replay_loop,
                    depth_units_per_metre: replay.depth_units_per_metre,
                    ..r
                }),
                other => other,
            };
            serve(args, source)
        }
        Command::Sim { command: SimCommand::Serve { serve: args, sim } } => {
            serve(args, SourceConfig::Sim(sim.config()?))
        }
        Command::Sim { command: SimCommand::Record { out, frames, sim } } => {
            let config = sim.config()?;
            let started = Instant::now();
            surrogate_service::sources::sim::record(&out, &config, frames, |done| {
                if done % 30 == 0 || done == frames {
                    eprintln!("surrogate: recorded {done}/{frames} frames");
                }
            })?;
            let secs = started.elapsed().as_secs_f64();
            println!(
                "surrogate: recorded {frames} frames ({:.1} simulated s) to {} in {secs:.1} s ({:.1} frames/s)",
                frames as f64 / config.rate_hz,
                out.display(),
                frames as f64 / secs
            );
            Ok(())
        }
        Command::Sim { command: SimCommand::Scene { sim } } => {
            let config = sim.config()?;
            let (scene, camera) = config.scene_and_camera()?;
            config.script.validate(&scene).context("--animate")?;
            let truth = scene.truth(0, 0.0, &camera.base_from_camera);
            let k = camera.intrinsics;
            let out = serde_json::json!({
                "seed": config.seed,
                "random_layout": config.random_layout,
                "tasks_layout": config.tasks_layout,
                "camera": {"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy},
                "base_from_camera": truth.base_from_camera,
                "mechanisms": truth.mechanisms,
                "labels": scene.labels(),
            });
            println!("{}", serde_json::to_string_pretty(&out)?);
            Ok(())
        }
    }
}
