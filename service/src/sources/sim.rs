//! The simulated busy box as a frame source: renders the scene at a fixed
//! rate and ingests each frame, with ground truth, into the store. Simulated
//! time is `frame_index / rate_hz`, not the wall clock, so a run is
//! reproducible for a seed even when rendering falls behind. [`record`] renders the same
//! frames into a recording instead.

use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use anyhow::Context as _;
use surrogate_compute::DepthImage;
use surrogate_formats::recording::{self, RecordingMeta, RecordingWriter};
use surrogate_sim::{
    JointTrajectory, LabelInfo, NoiseModel, Pose, RenderedFrame, Renderer, Scene, Script, SimError, VirtualKinect,
};
use tokio::sync::watch;

use crate::frames::{Frame, FrameStore, Payload};

/// Settings of the simulated source.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// Seed of the noise and (with `random_layout`) of the layout.
    pub seed: u64,
    /// Random but valid layout from the seed instead of the default one.
    pub random_layout: bool,
    /// The busy box laid out for the right arm's tasks
    /// ([`surrogate_sim::BusyBoxParams::right_arm_reach`]), seen from
    /// [`surrogate_sim::HeadPose::RIGHT_ARM_REACH`]; the planner must use that stance.
    pub tasks_layout: bool,
    /// Frames per second, wall clock and simulated.
    pub rate_hz: f64,
    /// Depth and colour error model.
    pub noise: NoiseModel,
    /// Animation from t = 0.
    pub script: Script,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            random_layout: false,
            tasks_layout: false,
            rate_hz: 15.0,
            noise: NoiseModel::kinect(),
            script: Script::default(),
        }
    }
}

impl SimConfig {
    /// The scene and the camera this configuration asks for.
    pub fn scene_and_camera(&self) -> Result<(Scene, VirtualKinect), SimError> {
        if self.random_layout && self.tasks_layout {
            return Err(SimError::InvalidParameter {
                field: "layout".into(),
                reason: "a random layout and the tasks layout exclude each other".into(),
            });
        }
        if self.tasks_layout {
            let scene = Scene::busy_box(&surrogate_sim::BusyBoxParams::right_arm_reach())?;
            let camera = VirtualKinect::pr2_head(
                surrogate_sim::HeadPose::RIGHT_ARM_REACH,
                VirtualKinect::default_pr2().intrinsics,
                self.noise.clone(),
            )?;
            return Ok((scene, camera));
        }
        let scene = if self.random_layout { Scene::random_busy_box(self.seed) } else { Scene::default_busy_box() };
        Ok((scene, VirtualKinect { noise: self.noise.clone(), ..VirtualKinect::default_pr2() }))
    }
}

/// One joint's animation, in simulated seconds from `start_s`.
#[derive(Debug, Clone)]
struct Animation {
    name: String,
    trajectory: JointTrajectory,
    start_s: f64,
}

#[derive(Debug)]
struct SimState {
    scene: Scene,
    next_frame_index: u64,
    animations: Vec<Animation>,
}

/// The running simulator, shared by the render loop and SimulatorService.
#[derive(Debug)]
pub struct SimHandle {
    state: Mutex<SimState>,
    renderer: Renderer,
    seed: u64,
    rate_hz: f64,
    labels: Vec<LabelInfo>,
}

/// An error about entry `index` of a request's list.
#[derive(Debug)]
pub struct IndexedSimError {
    pub index: usize,
    pub error: SimError,
}

impl SimHandle {
    pub fn new(config: &SimConfig) -> Result<Self, SimError> {
        if !(config.rate_hz.is_finite() && config.rate_hz > 0.0 && config.rate_hz <= 1000.0) {
            return Err(SimError::InvalidParameter {
                field: "rate_hz".into(),
                reason: format!("{} must be in (0, 1000]", config.rate_hz),
            });
        }
        let (scene, camera) = config.scene_and_camera()?;
        config.script.validate(&scene)?;
        let animations = config
            .script
            .entries
            .iter()
            .map(|(name, trajectory)| Animation { name: name.clone(), trajectory: trajectory.clone(), start_s: 0.0 })
            .collect();
        let labels = scene.labels();
        Ok(Self {
            state: Mutex::new(SimState { scene, next_frame_index: 0, animations }),
            renderer: Renderer::new(camera),
            seed: config.seed,
            rate_hz: config.rate_hz,
            labels,
        })
    }

    fn lock(&self) -> MutexGuard<'_, SimState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    pub fn labels(&self) -> &[LabelInfo] {
        &self.labels
    }

    pub fn camera(&self) -> &VirtualKinect {
        self.renderer.camera()
    }

    /// The scene now, the next frame index and the simulated time of that
    /// frame.
    pub fn snapshot(&self) -> (Scene, u64, f64) {
        let st = self.lock();
        (st.scene.clone(), st.next_frame_index, st.next_frame_index as f64 / self.rate_hz)
    }

    /// Advance one frame (animations applied) and render it. Blocking: call
    /// it off the async workers.
    pub fn step(&self) -> RenderedFrame {
        let (scene, index, time_s) = {
            let mut st = self.lock();
            let index = st.next_frame_index;
            st.next_frame_index += 1;
            let time_s = index as f64 / self.rate_hz;
            let SimState { scene, animations, .. } = &mut *st;
            for a in animations.iter() {
                let value = a.trajectory.value_at((time_s - a.start_s).max(0.0));
                // Validated against the limits when accepted; a value that
                // still fails (rounding at a limit) keeps the previous one.
                if let Err(e) = scene.set_joint(&a.name, value) {
                    tracing::warn!("animation of {}: {e}", a.name);
                }
            }
            (scene.clone(), index, time_s)
        };
        self.renderer.render(&scene, index, time_s, self.seed)
    }

    /// Set joints, all or nothing; stops their animations.
    pub fn set_joints(&self, joints: &[(String, f64)]) -> Result<Scene, IndexedSimError> {
        let mut st = self.lock();
        let mut scene = st.scene.clone();
        for (index, (name, value)) in joints.iter().enumerate() {
            unique_name(joints, index)?;
            scene.set_joint(name, *value).map_err(|error| IndexedSimError { index, error })?;
        }
        st.animations.retain(|a| !joints.iter().any(|(n, _)| *n == a.name));
        st.scene = scene.clone();
        Ok(scene)
    }

    /// Start animations at the next frame; validated as a whole. Returns the
    /// simulated start time.
    pub fn animate(&self, entries: Vec<(String, JointTrajectory)>) -> Result<f64, IndexedSimError> {
        let mut st = self.lock();
        for (index, (name, trajectory)) in entries.iter().enumerate() {
            unique_name(&entries, index)?;
            let one = Script { entries: vec![(name.clone(), trajectory.clone())] };
            one.validate(&st.scene).map_err(|error| IndexedSimError { index, error })?;
        }
        let start_s = st.next_frame_index as f64 / self.rate_hz;
        st.animations.retain(|a| !entries.iter().any(|(n, _)| *n == a.name));
        st.animations.extend(entries.into_iter().map(|(name, trajectory)| Animation { name, trajectory, start_s }));
        Ok(start_s)
    }
}

/// Entry `index` of a request's list must not repeat an earlier entry's name.
fn unique_name<T>(entries: &[(String, T)], index: usize) -> Result<(), IndexedSimError> {
    let name = &entries[index].0;
    if entries[..index].iter().any(|(n, _)| n == name) {
        return Err(IndexedSimError {
            index,
            error: SimError::InvalidParameter { field: "name".into(), reason: format!("{name:?} is repeated") },
        });
    }
    Ok(())
}

/// A rendered frame as a store frame.
pub fn frame_from_render(r: RenderedFrame, camera: &VirtualKinect, source: Arc<str>) -> Frame {
    let intrinsics = camera.intrinsics;
    let depth_is_mm = super::depth_is_whole_mm(&r.depth_m);
    Frame {
        id: 0,
        timestamp: crate::wire::frames::now_timestamp(),
        source,
        sequence: r.truth.frame_index,
        payload: Payload::Rgbd {
            intrinsics,
            depth: DepthImage { width: r.width, height: r.height, depth_m: r.depth_m },
            depth_is_mm,
            rgb: Some(r.rgb),
            labels: Some(r.labels),
        },
        base_from_camera: Some(camera.base_from_camera),
        truth: Some(Arc::new(r.truth)),
    }
}

/// Render and ingest frames at the configured rate until `stop` turns true.
/// Ticks that rendering overran are skipped, not bunched up.
pub async fn run(sim: Arc<SimHandle>, store: Arc<FrameStore>, mut stop: watch::Receiver<bool>) {
    let period = Duration::from_secs_f64(1.0 / sim.rate_hz());
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let source: Arc<str> = Arc::from("sim");
    loop {
        tokio::select! {
            _ = ticker.tick() => {}
            _ = stop.changed() => return,
        }
        if *stop.borrow() {
            return;
        }
        let s = Arc::clone(&sim);
        let rendered = match tokio::task::spawn_blocking(move || s.step()).await {
            Ok(r) => r,
            Err(e) => {
                tracing::error!("simulator render task failed: {e}; the simulated source stops");
                return;
            }
        };
        store.ingest(frame_from_render(rendered, sim.camera(), Arc::clone(&source)));
    }
}

/// Renders `frames` frames of the simulator configured by `config` (from t = 0, deterministic)
/// into a recording at `dir`, which must not exist or be empty. `progress` is called after
/// each frame.
pub fn record(dir: &Path, config: &SimConfig, frames: u64, mut progress: impl FnMut(u64)) -> anyhow::Result<()> {
    if frames == 0 {
        anyhow::bail!("--frames must be > 0");
    }
    let sim = SimHandle::new(config).context("configuring the simulator")?;
    let mut writer =
        RecordingWriter::create(dir).with_context(|| format!("creating the recording {}", dir.display()))?;
    for i in 0..frames {
        let f = sim.step();
        writer
            .write_frame(&f.truth, f.width, f.height, &f.depth_m, &f.rgb, &f.labels)
            .with_context(|| format!("writing frame {i} to {}", dir.display()))?;
        progress(i + 1);
    }
    let meta = RecordingMeta {
        format: recording::FORMAT.into(),
        camera: sim.camera().intrinsics,
        base_from_camera: Pose::from(&sim.camera().base_from_camera),
        depth_units_per_metre: recording::DEPTH_UNITS_PER_METRE,
        seed: config.seed,
        random_layout: config.random_layout,
        tasks_layout: config.tasks_layout,
        rate_hz: config.rate_hz,
        script: config.script.clone(),
        labels: sim.labels().to_vec(),
        frames,
    };
    writer.finish(&meta).with_context(|| format!("finishing the recording {}", dir.display()))?;
    Ok(())
}
