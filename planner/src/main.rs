//! `surrogate-planner`: serve `surrogate.v1.PlannerService` for a robot model (our PR2 by
//! default) with a simulated robot, optionally moving the simulated busy box's mechanisms.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context as _;
use clap::Parser;
use surrogate_planner::grpc::server::{self, DEFAULT_MAX_MESSAGE_BYTES, ServerConfig};
use surrogate_planner::robot::RobotModel;
use surrogate_planner::{Planner, PlannerConfig};

#[derive(Debug, Parser)]
#[command(name = "surrogate-planner", version, about = "Surrogate's on-robot planner (gRPC)")]
struct Cli {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:50061")]
    addr: SocketAddr,
    /// Robot URDF; default: the built-in PR2 model (urdf/pr2.urdf).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// Base link of the planning chain.
    #[arg(long, default_value = "base_link")]
    base_link: String,
    /// Tip link (tool frame) of the planning chain.
    #[arg(long, default_value = "r_gripper_tool_frame")]
    tip_link: String,
    /// PR2 torso height, metres (locked while the arm plans).
    #[arg(long, default_value_t = 0.15)]
    torso_m: f64,
    /// PR2 head pan, radians (locked; the head's links are obstacles for the arm).
    #[arg(long, default_value_t = 0.0)]
    head_pan_rad: f64,
    /// PR2 head tilt, radians.
    #[arg(long, default_value_t = 0.72)]
    head_tilt_rad: f64,
    /// Where the simulated right arm starts: `home` (elbow bent in front of the torso) or
    /// `tucked` (the PR2's standard tuck, clear of a table the robot stands close to).
    #[arg(long, value_enum, default_value = "home")]
    start: Start,
    /// Simulator endpoint whose mechanisms follow the gripper, e.g. http://127.0.0.1:50051.
    #[arg(long)]
    simulator: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Start {
    Home,
    Tucked,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .init();
    let cli = Cli::parse();
    // Our PR2 gets its tuned set-up (torso locked, left arm tucked, finger contact links);
    // another URDF gets the generic one.
    let (model, config) = match &cli.urdf {
        Some(p) => {
            let model = RobotModel::from_urdf_file(p).with_context(|| format!("loading {}", p.display()))?;
            let config = PlannerConfig::generic(&model, &cli.base_link, &cli.tip_link)?;
            (model, config)
        }
        None => {
            let mut config = PlannerConfig::pr2_right_arm_with_head(cli.torso_m, cli.head_pan_rad, cli.head_tilt_rad);
            if cli.start == Start::Tucked {
                config.home = surrogate_planner::planner::PR2_RIGHT_TUCKED.to_vec();
            }
            config.base_link = cli.base_link.clone();
            config.tip_link = cli.tip_link.clone();
            (RobotModel::pr2(), config)
        }
    };
    let planner = Planner::new(model, config).context("setting up the planning chain")?;
    server::run(
        planner,
        ServerConfig { addr: cli.addr, max_message_bytes: DEFAULT_MAX_MESSAGE_BYTES, simulator: cli.simulator },
    )
    .await
}
