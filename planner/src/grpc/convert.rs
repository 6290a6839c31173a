//! Wire messages to planner types and back; every input is validated here with the request's
//! field path.

use nalgebra::{Isometry3, Point3, Unit, Vector3};
use surrogate_proto::convert::{decode_cloud, decode_transform, encode_transform};
use surrogate_proto::v1 as pb;

use crate::collision::TablePlane;
use crate::error::{PlannerError, Result};
use crate::execution::ExecutionState;
use crate::trajectory::Trajectory;

/// The finite points of a cloud, as f64.
pub fn points(msg: &pb::PointCloud2, field: &str) -> Result<Vec<Point3<f64>>> {
    let decoded = decode_cloud(msg, field)?;
    Ok(decoded
        .cloud
        .points
        .iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .map(|p| Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .collect())
}

pub fn vector(v: Option<&pb::Vector3>, field: &str) -> Result<Vector3<f64>> {
    let v = v.ok_or_else(|| PlannerError::invalid(field, "is required"))?;
    let out = Vector3::new(v.x, v.y, v.z);
    if !out.iter().all(|c| c.is_finite()) {
        return Err(PlannerError::invalid(field, format!("({}, {}, {}) is not finite", v.x, v.y, v.z)));
    }
    Ok(out)
}

pub fn unit(v: Option<&pb::Vector3>, field: &str) -> Result<Unit<Vector3<f64>>> {
    let v = vector(v, field)?;
    Unit::try_new(v, 1e-9).ok_or_else(|| PlannerError::invalid(field, "must be non-zero"))
}

pub fn transform(t: Option<&pb::Transform>, field: &str) -> Result<Isometry3<f64>> {
    let t = t.ok_or_else(|| PlannerError::invalid(field, "is required"))?;
    Ok(decode_transform(t, field)?)
}

pub fn support_plane(p: &pb::SupportPlane, field: &str) -> Result<TablePlane> {
    let normal = unit(p.normal.as_ref(), &format!("{field}.normal"))?;
    let f = |v: f64, name: &str| -> Result<f64> {
        if v.is_finite() { Ok(v) } else { Err(PlannerError::invalid(format!("{field}.{name}"), "is not finite")) }
    };
    let (x0, x1, y0, y1) =
        (f(p.x_min_m, "x_min_m")?, f(p.x_max_m, "x_max_m")?, f(p.y_min_m, "y_min_m")?, f(p.y_max_m, "y_max_m")?);
    if x0 >= x1 {
        return Err(PlannerError::invalid(format!("{field}.x_max_m"), "must exceed x_min_m"));
    }
    if y0 >= y1 {
        return Err(PlannerError::invalid(format!("{field}.y_max_m"), "must exceed y_min_m"));
    }
    let thickness = f(p.thickness_m, "thickness_m")?;
    if thickness < 0.0 {
        return Err(PlannerError::invalid(format!("{field}.thickness_m"), "must be >= 0"));
    }
    Ok(TablePlane {
        normal: normal.into_inner(),
        d: f(p.d_m, "d_m")?,
        xy_min: [x0, y0],
        xy_max: [x1, y1],
        thickness_m: if thickness == 0.0 { 0.05 } else { thickness },
    })
}

pub fn trajectory(traj: &Trajectory, names: &[String]) -> pb::PlannedTrajectory {
    pb::PlannedTrajectory {
        joint_names: names.to_vec(),
        points: traj
            .sampled(0.01)
            .into_iter()
            .map(|p| pb::PlannedPoint { time_s: p.time_s, positions: p.positions, velocities: p.velocities })
            .collect(),
        duration_s: traj.duration_s(),
    }
}

pub fn pose(iso: &Isometry3<f64>) -> pb::Transform {
    encode_transform(iso)
}

pub fn state(s: ExecutionState) -> pb::ExecutionState {
    use pb::ExecutionState as E;
    match s {
        ExecutionState::Idle => E::Idle,
        ExecutionState::Executing => E::Executing,
        ExecutionState::Pausing => E::Pausing,
        ExecutionState::Paused => E::Paused,
        ExecutionState::StoppingHeartbeat => E::StoppingHeartbeat,
        ExecutionState::StoppedHeartbeat => E::StoppedHeartbeat,
        ExecutionState::Canceling => E::Canceling,
        ExecutionState::Succeeded => E::Succeeded,
        ExecutionState::Canceled => E::Canceled,
        ExecutionState::Aborted => E::Aborted,
    }
}
