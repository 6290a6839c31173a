//! `surrogate-cli`: a command-line client of the perception service.
//!
//! - `info`: print the backend the server uses and its limits.
//! - `selfcheck`: wait for health SERVING, then run PCL's test-cloud oracles
//!   through the service and print a check / expected / got / PASS-FAIL
//!   table; exits non-zero on any failure.
//! - `frames`: stream frames and summarise them (ids, skips, rate, valid
//!   depth, the simulator's ground truth).
//! - `tasks`: a scripted supervisor runs the busy-box tasks through the session
//!   service at the approve and manual levels and reports each one.
//! - `review`: a session journal read back offline, one line per accepted input, or the
//!   world state at one version.
//!
//! Every call carries a deadline (`Request::set_timeout`, which sends
//! `grpc-timeout` so the server learns it too).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use nalgebra::{Isometry3, Vector3};
use surrogate_compute::{CloudPoint, Intrinsics};
use surrogate_proto::convert;
use surrogate_proto::v1::downsample_request::Method;
use surrogate_proto::v1::perception_service_client::PerceptionServiceClient;
use surrogate_proto::v1::{
    DetectedPlane, DownsampleRequest, FitPlanesRequest, GetInfoRequest, GetInfoResponse, IcpAssociation, IcpMethod,
    PointCloud2, RegisterCloudsRequest, RegisterCloudsResponse, VoxelGrid,
};
use tonic::transport::{Channel, Endpoint};
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;

mod frames;

use surrogate_cli::{oracles, tasks};

pub(crate) use surrogate_cli::MAX_MESSAGE_BYTES;

/// Deadline of small calls (info, health).
pub(crate) const SHORT_DEADLINE: Duration = Duration::from_secs(5);

#[derive(Debug, Parser)]
#[command(name = "surrogate-cli", version, about = "Client of the Surrogate perception service")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the backend in use and the server's limits.
    Info {
        #[arg(long, default_value = "http://127.0.0.1:50051")]
        addr: String,
    },
    /// Check a running server end to end against PCL's test-cloud oracles.
    Selfcheck {
        #[arg(long, default_value = "http://127.0.0.1:50051")]
        addr: String,
        /// Folder with bun0.pcd, bun4.pcd, sac_plane_test.pcd, ...
        #[arg(long, default_value = "tests/data/clouds")]
        data: PathBuf,
        /// How long to wait for the server to report SERVING, in seconds.
        #[arg(long, default_value_t = 30)]
        wait_secs: u64,
        /// Deadline of each kernel call, in seconds.
        #[arg(long, default_value_t = 60)]
        deadline_secs: u64,
    },
    /// Stream frames from the service and summarise them.
    Frames {
        #[arg(long, default_value = "http://127.0.0.1:50051")]
        addr: String,
        /// Frames to receive.
        #[arg(long, default_value_t = 30)]
        count: u64,
        /// Highest rate to ask for, in Hz (0 = every frame).
        #[arg(long, default_value_t = 0.0)]
        max_rate_hz: f64,
        /// How long to wait for health SERVING and for each frame, in seconds.
        #[arg(long, default_value_t = 30)]
        wait_secs: u64,
    },
    /// Run the busy-box tasks with a scripted supervisor (the service needs `--planner`).
    Tasks {
        #[arg(long, default_value = "http://127.0.0.1:50051")]
        addr: String,
        /// Comma-separated: flap, lever, soda, valve, drawer (default: all).
        #[arg(long, default_value = "all")]
        tasks: String,
        /// Comma-separated levels: approve, manual, teleop (joint-by-joint baseline).
        #[arg(long, default_value = "approve,manual")]
        levels: String,
        /// How long to wait for health SERVING, in seconds.
        #[arg(long, default_value_t = 60)]
        wait_secs: u64,
    },
    /// After-action review of a session journal (`surrogate serve --journal PATH`), read
    /// offline: one line per accepted input, with who gave it, the phase after it and what it
    /// logged.
    Review {
        /// The journal file (it is only read).
        journal: PathBuf,
        /// Print the world state right after this version (JSON) instead of the timeline.
        #[arg(long)]
        at: Option<u64>,
        /// The timeline as JSON, one step per line.
        #[arg(long)]
        json: bool,
    },
}

/// Errors print as one readable chain (no backtrace) and exit with 1.
fn main() -> std::process::ExitCode {
    match real_main() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("surrogate-cli: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn real_main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    match cli.command {
        Command::Info { addr } => rt.block_on(info(&addr)),
        Command::Selfcheck { addr, data, wait_secs, deadline_secs } => {
            let failed = rt.block_on(selfcheck(
                &addr,
                &data,
                Duration::from_secs(wait_secs),
                Duration::from_secs(deadline_secs),
            ))?;
            if failed > 0 {
                anyhow::bail!("selfcheck: {failed} check(s) failed");
            }
            Ok(())
        }
        Command::Tasks { addr, tasks, levels, wait_secs } => rt.block_on(async {
            let tasks = tasks::select_tasks(&tasks)?;
            let modes = levels
                .split(',')
                .map(|l| match l.trim() {
                    "approve" => Ok(tasks::Mode::Approve),
                    "manual" => Ok(tasks::Mode::Manual),
                    "teleop" => Ok(tasks::Mode::Teleop),
                    other => anyhow::bail!("unknown level {other:?}: approve, manual or teleop"),
                })
                .collect::<anyhow::Result<Vec<_>>>()?;
            let channel = wait_serving(&addr, Duration::from_secs(wait_secs)).await?;
            let reports = tasks::run_all(channel, &tasks, &modes).await?;
            let failed = reports.iter().filter(|r| !r.success).count();
            if failed > 0 {
                anyhow::bail!("{failed} of {} task runs failed", reports.len());
            }
            Ok(())
        }),
        Command::Review { journal, at, json } => {
            use std::io::Write as _;
            let read = || format!("reading the journal {}", journal.display());
            let text = if let Some(version) = at {
                let state = surrogate_session::state_at(&journal, version).with_context(read)?;
                serde_json::to_string_pretty(&state)? + "\n"
            } else {
                let review = surrogate_session::review(&journal).with_context(read)?;
                if json {
                    let lines: Vec<String> =
                        review.steps.iter().map(serde_json::to_string).collect::<Result<_, _>>()?;
                    lines.join("\n") + "\n"
                } else {
                    surrogate_cli::review::timeline(&review)
                }
            };
            // A reader that stops early (`| head`) is no error.
            match std::io::stdout().lock().write_all(text.as_bytes()) {
                Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
                _ => Ok(()),
            }
        }
        Command::Frames { addr, count, max_rate_hz, wait_secs } => rt.block_on(async {
            let wait = Duration::from_secs(wait_secs);
            let channel = wait_serving(&addr, wait).await?;
            frames::frames(channel, count, max_rate_hz, wait).await
        }),
    }
}

fn with_deadline<T>(msg: T, deadline: Duration) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    r.set_timeout(deadline);
    r
}

fn endpoint(addr: &str) -> anyhow::Result<Endpoint> {
    Ok(Endpoint::from_shared(addr.to_string())
        .with_context(|| format!("bad address {addr:?}"))?
        .connect_timeout(Duration::from_secs(2)))
}

fn client(channel: Channel) -> PerceptionServiceClient<Channel> {
    PerceptionServiceClient::new(channel)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES)
}

async fn get_info(c: &mut PerceptionServiceClient<Channel>) -> anyhow::Result<GetInfoResponse> {
    Ok(c.get_info(with_deadline(GetInfoRequest {}, SHORT_DEADLINE)).await?.into_inner())
}

async fn info(addr: &str) -> anyhow::Result<()> {
    let channel = endpoint(addr)?.connect().await.with_context(|| format!("connecting to {addr}"))?;
    let i = get_info(&mut client(channel)).await?;
    println!("backend:         {:?}", i.kind());
    println!("adapter:         {}", i.adapter_name);
    println!("driver:          {}", i.driver);
    println!("device type:     {}", i.device_type);
    println!("requested:       {:?}", i.requested());
    if !i.no_gpu_reason.is_empty() {
        println!("no GPU because:  {}", i.no_gpu_reason);
    }
    if !i.gpu_lost_reason.is_empty() {
        println!("GPU lost:        {}", i.gpu_lost_reason);
    }
    println!("service version: {}", i.service_version);
    if let Some(l) = i.limits {
        println!(
            "limits:          {} MiB messages, {} points, {} hypotheses, {} planes, {} ICP iterations, {} ms deadline",
            l.max_message_bytes >> 20,
            l.max_points,
            l.max_hypotheses,
            l.max_planes,
            l.max_icp_iterations,
            l.request_timeout_ms
        );
    }
    Ok(())
}

/// Poll health until SERVING or `wait` passes; returns the connected channel.
async fn wait_serving(addr: &str, wait: Duration) -> anyhow::Result<Channel> {
    let until = Instant::now() + wait;
    let mut last;
    loop {
        match endpoint(addr)?.connect().await {
            Ok(ch) => {
                let req = HealthCheckRequest { service: surrogate_proto::PERCEPTION_SERVICE_NAME.into() };
                match HealthClient::new(ch.clone()).check(with_deadline(req, SHORT_DEADLINE)).await {
                    Ok(r) if r.get_ref().status() == ServingStatus::Serving => return Ok(ch),
                    Ok(r) => last = format!("health {:?}", r.get_ref().status()),
                    Err(s) => last = format!("health check: {:?} {}", s.code(), s.message()),
                }
            }
            Err(e) => last = format!("connect: {e}"),
        }
        if Instant::now() >= until {
            anyhow::bail!("{addr} not SERVING after {wait:?} ({last})");
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}

/// One row of the result table.
struct Row {
    check: String,
    expected: String,
    got: String,
    pass: bool,
    ms: f64,
}

struct Table(Vec<Row>);

impl Table {
    fn push(&mut self, check: &str, expected: String, got: String, pass: bool, ms: f64) {
        self.0.push(Row { check: check.into(), expected, got, pass, ms });
    }

    /// A check that could not run at all.
    fn error(&mut self, check: &str, expected: String, e: &anyhow::Error, ms: f64) {
        self.push(check, expected, format!("error: {e:#}"), false, ms);
    }

    fn print(&self) {
        let w = |f: fn(&Row) -> &str, min: usize| self.0.iter().map(|r| f(r).len()).max().unwrap_or(0).max(min);
        let (wc, we, wg) = (w(|r| &r.check, 5), w(|r| &r.expected, 8), w(|r| &r.got, 3));
        println!("{:<wc$}  {:<we$}  {:<wg$}  {:<6}  {:>9}", "check", "expected", "got", "result", "time ms");
        println!("{}", "-".repeat(wc + we + wg + 6 + 9 + 8));
        for r in &self.0 {
            println!(
                "{:<wc$}  {:<we$}  {:<wg$}  {:<6}  {:>9.1}",
                r.check,
                r.expected,
                r.got,
                if r.pass { "PASS" } else { "FAIL" },
                r.ms
            );
        }
    }
}

struct Clouds {
    dir: PathBuf,
}

struct Loaded {
    width: u32,
    height: u32,
    points: Vec<CloudPoint>,
}

impl Clouds {
    fn load(&self, name: &str) -> anyhow::Result<Loaded> {
        let path = self.dir.join(name);
        let pcd = surrogate_formats::read_pcd(&path).with_context(|| format!("reading {}", path.display()))?;
        Ok(Loaded {
            width: pcd.width(),
            height: pcd.height(),
            points: pcd.xyz().with_context(|| format!("xyz of {}", path.display()))?,
        })
    }

    fn msg(&self, name: &str) -> anyhow::Result<PointCloud2> {
        let c = self.load(name)?;
        Ok(convert::encode_points(c.width, c.height, &c.points, name, None))
    }
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

async fn selfcheck(addr: &str, data: &Path, wait: Duration, deadline: Duration) -> anyhow::Result<usize> {
    let t0 = Instant::now();
    let channel = wait_serving(addr, wait).await?;
    println!("{addr} is SERVING (after {:.0} ms)", ms_since(t0));
    let mut c = client(channel);
    let clouds = Clouds { dir: data.to_path_buf() };
    let mut table = Table(Vec::new());

    let t = Instant::now();
    match get_info(&mut c).await {
        Ok(i) => {
            let got = format!("{:?} / {} ({})", i.kind(), i.adapter_name, i.device_type);
            println!("backend: {got}; driver {}", i.driver);
            table.push("GetInfo backend", "a backend".into(), got, true, ms_since(t));
        }
        Err(e) => table.error("GetInfo backend", "a backend".into(), &e, ms_since(t)),
    }

    check_voxel(&mut c, &clouds, deadline, &mut table).await;
    check_icp_bunny(&mut c, &clouds, deadline, &mut table).await;
    check_sac_plane(&mut c, &clouds, deadline, &mut table).await;
    check_table_plane(&mut c, &clouds, deadline, &mut table).await;
    check_milk(&mut c, &clouds, deadline, &mut table).await;

    println!();
    table.print();
    let failed = table.0.iter().filter(|r| !r.pass).count();
    println!("\n{} passed, {failed} failed (total {:.1} s)", table.0.len() - failed, t0.elapsed().as_secs_f64());
    Ok(failed)
}

async fn check_voxel(c: &mut PerceptionServiceClient<Channel>, clouds: &Clouds, deadline: Duration, table: &mut Table) {
    let name = "Downsample voxel 0.02 bun0";
    let expected = "103 points".to_string();
    let t = Instant::now();
    let r = async {
        let req = DownsampleRequest {
            cloud: Some(clouds.msg("bun0.pcd")?),
            method: Some(Method::VoxelGrid(VoxelGrid { leaf_size_m: 0.02 })),
        };
        let r = c.downsample(with_deadline(req, deadline)).await?.into_inner();
        anyhow::Ok(r.cloud.map(|c| c.width as u64 * c.height as u64).unwrap_or(0))
    }
    .await;
    match r {
        Ok(n) => table.push(name, expected, format!("{n} points"), n == 103, ms_since(t)),
        Err(e) => table.error(name, expected, &e, ms_since(t)),
    }
}

/// Largest element difference of the top 3x4 block.
fn max_abs_diff_3x4(got: &[f64], want: &[[f64; 4]; 3]) -> f64 {
    let mut worst = 0f64;
    for (r, row) in want.iter().enumerate() {
        for (col, w) in row.iter().enumerate() {
            let g = got.get(r * 4 + col).copied().unwrap_or(f64::NAN);
            worst = worst.max((g - w).abs());
        }
    }
    worst
}

async fn check_icp_bunny(
    c: &mut PerceptionServiceClient<Channel>,
    clouds: &Clouds,
    deadline: Duration,
    table: &mut Table,
) {
    let name = "RegisterClouds bun0->bun4 p2p NN";
    let want = oracles::BUN0_TO_BUN4_PCL;
    let expected = "PCL transform, max |diff| <= 1e-3".to_string();
    let t = Instant::now();
    let r = async {
        let req = oracles::bun0_to_bun4_request(clouds.msg("bun0.pcd")?, clouds.msg("bun4.pcd")?);
        anyhow::Ok(c.register_clouds(with_deadline(req, deadline)).await?.into_inner())
    }
    .await;
    match r {
        Ok(r) => {
            let d = max_abs_diff_3x4(&r.target_from_source_matrix, &want);
            let got =
                format!("max |diff| {d:.2e}, {} it, {:?}, {} pairs", r.iterations, r.stop_reason(), r.correspondences);
            table.push(name, expected, got, d <= 1e-3, ms_since(t));
        }
        Err(e) => table.error(name, expected, &e, ms_since(t)),
    }
}

/// The best plane of one cloud: 1000 hypotheses, seed 1.
async fn dominant_plane(
    c: &mut PerceptionServiceClient<Channel>,
    clouds: &Clouds,
    cloud: &str,
    distance_threshold_m: f32,
    deadline: Duration,
) -> anyhow::Result<DetectedPlane> {
    let req = FitPlanesRequest {
        cloud: Some(clouds.msg(cloud)?),
        distance_threshold_m,
        hypotheses: 1000,
        seed: 1,
        max_planes: 1,
        min_inliers: 0,
    };
    let r = c.fit_planes(with_deadline(req, deadline)).await?.into_inner();
    r.planes.into_iter().next().context("no plane found")
}

async fn check_sac_plane(
    c: &mut PerceptionServiceClient<Channel>,
    clouds: &Clouds,
    deadline: Duration,
    table: &mut Table,
) {
    let name = "FitPlanes sac_plane_test 0.03";
    let want = [-0.8964, -0.5868, -1.208];
    let expected = format!(">2000 inliers, n/d within 0.1 of {want:?}");
    let t = Instant::now();
    let r = dominant_plane(c, clouds, "sac_plane_test.pcd", 0.03, deadline).await;
    match r {
        Ok(p) => {
            let ratios = [p.a / p.d, p.b / p.d, p.c / p.d];
            let close = ratios.iter().zip(want).all(|(g, w)| (g - w).abs() < 0.1);
            let got = format!("{} inliers, n/d ({:.3}, {:.3}, {:.3})", p.inlier_count, ratios[0], ratios[1], ratios[2]);
            table.push(name, expected, got, p.inlier_count > 2000 && close, ms_since(t));
        }
        Err(e) => table.error(name, expected, &e, ms_since(t)),
    }
}

async fn check_table_plane(
    c: &mut PerceptionServiceClient<Channel>,
    clouds: &Clouds,
    deadline: Duration,
    table: &mut Table,
) {
    let name = "FitPlanes table_scene_mug 0.01";
    let want = Vector3::new(0.0162, -0.8378, -0.5457).normalize();
    let want_inliers = 123_740f64;
    let expected = "normal within 2 deg of (0.0162,-0.8378,-0.5457), inliers 123740 +-5%".to_string();
    let t = Instant::now();
    let r = dominant_plane(c, clouds, "table_scene_mug_stereo_textured.pcd", 0.01, deadline).await;
    match r {
        Ok(p) => {
            let n = Vector3::new(p.a, p.b, p.c);
            // Up to sign: a plane's normal has two orientations.
            let angle = n.dot(&want).abs().min(1.0).acos().to_degrees();
            let rel = (p.inlier_count as f64 - want_inliers).abs() / want_inliers;
            let got = format!(
                "angle {angle:.2} deg, {} inliers ({:+.1}%)",
                p.inlier_count,
                (p.inlier_count as f64 / want_inliers - 1.0) * 100.0
            );
            table.push(name, expected, got, angle <= 2.0 && rel <= 0.05, ms_since(t));
        }
        Err(e) => table.error(name, expected, &e, ms_since(t)),
    }
}

/// Least-squares pinhole intrinsics of an organised cloud: u = fx x/z + cx
/// and v = fy y/z + cy over its valid pixels. The PCD carries no
/// CameraInfo, and projective association needs the grid's own intrinsics.
fn estimate_intrinsics(c: &Loaded) -> anyhow::Result<Intrinsics> {
    let fit = |pairs: &mut dyn Iterator<Item = (f64, f64)>| -> Option<(f64, f64)> {
        let (mut n, mut sx, mut sy, mut sxx, mut sxy) = (0f64, 0f64, 0f64, 0f64, 0f64);
        for (x, y) in pairs {
            n += 1.0;
            sx += x;
            sy += y;
            sxx += x * x;
            sxy += x * y;
        }
        let den = n * sxx - sx * sx;
        if n < 10.0 || den.abs() < 1e-12 {
            return None;
        }
        let f = (n * sxy - sx * sy) / den;
        Some((f, (sy - f * sx) / n))
    };
    let w = c.width as usize;
    let valid = || c.points.iter().enumerate().filter(|(_, p)| p.iter().all(|v| v.is_finite()) && p[2] > 0.0);
    let (fx, cx) =
        fit(&mut valid().map(|(i, p)| ((p[0] / p[2]) as f64, (i % w) as f64))).context("cannot fit fx, cx")?;
    let (fy, cy) =
        fit(&mut valid().map(|(i, p)| ((p[1] / p[2]) as f64, (i / w) as f64))).context("cannot fit fy, cy")?;
    Ok(Intrinsics { width: c.width, height: c.height, fx, fy, cx, cy })
}

/// milk.pcd is an exact subset of the scene: move it by a known transform
/// (10 deg about the camera z axis, then 3 cm along x) and register it back
/// onto the organised scene; the answer must be the inverse.
async fn check_milk(c: &mut PerceptionServiceClient<Channel>, clouds: &Clouds, deadline: Duration, table: &mut Table) {
    let expected = "inverse of the applied motion within 2 mm / 0.2 deg".to_string();
    let prepared = (|| {
        let milk = clouds.load("milk.pcd")?;
        let scene = clouds.load("milk_cartoon_all_small_clorox.pcd")?;
        let k = estimate_intrinsics(&scene)?;
        let moved_from_model = oracles::milk_moved_from_model();
        let moved = oracles::moved(&milk.points, &moved_from_model);
        let source = convert::encode_unorganized(&moved, "camera", None);
        let target = convert::encode_points(scene.width, scene.height, &scene.points, "camera", None);
        anyhow::Ok((k, moved_from_model.inverse(), source, target))
    })();
    let (k, want, source, target) = match prepared {
        Ok(v) => v,
        Err(e) => {
            table.error("RegisterClouds milk->scene", expected, &e, 0.0);
            return;
        }
    };
    println!("scene intrinsics fitted from its grid: fx {:.2} fy {:.2} cx {:.2} cy {:.2}", k.fx, k.fy, k.cx, k.cy);
    for association in [IcpAssociation::Projective, IcpAssociation::NearestNeighbor] {
        let name = match association {
            IcpAssociation::Projective => "RegisterClouds milk->scene p2plane PROJ",
            _ => "RegisterClouds milk->scene p2plane NN",
        };
        let t = Instant::now();
        let req = RegisterCloudsRequest {
            source: Some(source.clone()),
            target: Some(target.clone()),
            target_camera_info: Some(convert::encode_intrinsics(&k, "camera")),
            method: IcpMethod::PointToPlane as i32,
            association: association as i32,
            max_iterations: 100,
            max_correspondence_distance_m: 0.1,
            translation_epsilon_m: 1e-5,
            rotation_epsilon_rad: 1e-5,
            ..Default::default()
        };
        match c.register_clouds(with_deadline(req, deadline)).await {
            Ok(r) => {
                let r = r.into_inner();
                let (pass, got) = compare_pose(&r, &want);
                table.push(name, expected.clone(), got, pass, ms_since(t));
            }
            Err(s) => table.error(name, expected.clone(), &anyhow::Error::from(s), ms_since(t)),
        }
    }
}

fn compare_pose(r: &RegisterCloudsResponse, want: &Isometry3<f64>) -> (bool, String) {
    let Some(got) = r.target_from_source.as_ref().and_then(|t| convert::decode_transform(t, "t").ok()) else {
        return (false, "no transform in the response".into());
    };
    let delta = want.inverse() * got;
    let dt_mm = delta.translation.vector.norm() * 1e3;
    let dr_deg = delta.rotation.angle().to_degrees();
    let pass = dt_mm <= 2.0 && dr_deg <= 0.2;
    (
        pass,
        format!(
            "err {dt_mm:.3} mm / {dr_deg:.4} deg, {} it, {:?}, fitness {:.2}",
            r.iterations,
            r.stop_reason(),
            r.fitness
        ),
    )
}
