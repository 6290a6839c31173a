//! URDF parsing and forward kinematics against the reference values of the real PR2, Panda and
//! UR5 files (tests/data/README.md), our PR2 model against the real one, and Jacobians against
//! finite differences.
#![expect(clippy::unwrap_used, reason = "tests")]
#![allow(clippy::approx_constant, reason = "reference values as the data README prints them")]

use nalgebra::{Isometry3, Matrix3};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use surrogate_planner::robot::{Chain, ChainOptions, RobotModel, pose_error};

fn data(name: &str) -> String {
    format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn set(chain: &Chain, values: &[(&str, f64)]) -> Vec<f64> {
    let mut q = vec![0.0; chain.dof()];
    for (n, v) in values {
        q[chain.var_index(n).unwrap_or_else(|| panic!("no joint {n}"))] = *v;
    }
    q
}

fn assert_pose(t: &Isometry3<f64>, pos: [f64; 3], rows: [[f64; 3]; 3]) {
    let p = t.translation.vector;
    for i in 0..3 {
        assert!((p[i] - pos[i]).abs() < 1e-5, "position {p:?} vs {pos:?}");
    }
    let r: Matrix3<f64> = *t.rotation.to_rotation_matrix().matrix();
    for i in 0..3 {
        for j in 0..3 {
            assert!((r[(i, j)] - rows[i][j]).abs() < 1e-5, "rotation {r} vs {rows:?}");
        }
    }
}

const I3: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

#[test]
fn real_files_parse_with_expected_counts() {
    let pr2 = RobotModel::from_urdf_file(data("pr2_moveit_resources.urdf")).unwrap();
    assert_eq!((pr2.links.len(), pr2.joints.len(), pr2.movable_joint_count()), (95, 94, 45));
    assert_eq!(pr2.joints.iter().filter(|j| j.mimic.is_some()).count(), 6);
    let panda = RobotModel::from_urdf_file(data("panda.urdf")).unwrap();
    assert_eq!((panda.links.len(), panda.joints.len(), panda.movable_joint_count()), (13, 12, 9));
    let ur5 = RobotModel::from_urdf_file(data("ur5_robot.urdf")).unwrap();
    assert_eq!((ur5.links.len(), ur5.joints.len(), ur5.movable_joint_count()), (11, 10, 6));
    // The prismatic joint without <origin> defaults to identity.
    let j = &pr2.joints[pr2.joint_index("r_gripper_joint").unwrap()];
    assert_eq!(j.parent_from_joint, Isometry3::identity());
    // Continuous joints are unbounded.
    let j = &pr2.joints[pr2.joint_index("r_forearm_roll_joint").unwrap()];
    assert!(j.lower.is_infinite() && j.upper.is_infinite());
}

#[test]
fn panda_fk_matches_reference() {
    let m = RobotModel::from_urdf_file(data("panda.urdf")).unwrap();
    let c8 = Chain::new(&m, "panda_link0", "panda_link8", &ChainOptions::default()).unwrap();
    assert_eq!(c8.dof(), 7);
    assert_pose(&c8.fk(&[0.0; 7]), [0.088, 0.0, 0.926], [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]);
    let tcp = Chain::new(&m, "panda_link0", "panda_hand_tcp", &ChainOptions::default()).unwrap();
    assert_pose(
        &tcp.fk(&[0.0; 7]),
        [0.088, 0.0, 0.8226],
        [[0.707107, 0.707107, 0.0], [0.707107, -0.707107, 0.0], [0.0, 0.0, -1.0]],
    );
    let q = [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398];
    assert_pose(&tcp.fk(&q), [0.306891, 0.0, 0.486882], [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]);
    let q = [0.3, -0.5, 0.2, -2.0, 0.4, 1.8, -0.6];
    assert_pose(
        &c8.fk(&q),
        [0.339647, 0.249705, 0.681516],
        [[0.468014, 0.875982, 0.116694], [0.789355, -0.473750, 0.390487], [0.397344, -0.090640, -0.913183]],
    );
}

#[test]
fn ur5_fk_matches_reference() {
    let m = RobotModel::from_urdf_file(data("ur5_robot.urdf")).unwrap();
    let c = Chain::new(&m, "base_link", "tool0", &ChainOptions::default()).unwrap();
    assert_eq!(c.dof(), 6);
    assert_pose(
        &c.fk(&[0.0; 6]),
        [0.817250, 0.191450, -0.005491],
        [[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]],
    );
    let q = set(&c, &[("shoulder_lift_joint", -1.5707963), ("wrist_1_joint", -1.5707963)]);
    assert_pose(&c.fk(&q), [0.0, 0.191450, 1.001059], [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]);
    let q = set(
        &c,
        &[
            ("shoulder_pan_joint", 0.3),
            ("shoulder_lift_joint", -1.2),
            ("elbow_joint", 1.4),
            ("wrist_1_joint", -0.9),
            ("wrist_2_joint", 0.5),
            ("wrist_3_joint", 0.2),
        ],
    );
    assert_pose(
        &c.fk(&q),
        [0.547867, 0.359330, 0.360374],
        [[-0.889577, -0.447636, 0.090964], [0.216658, -0.238170, 0.946749], [-0.402134, 0.861915, 0.308854]],
    );
}

const R_TEST: [(&str, f64); 8] = [
    ("torso_lift_joint", 0.2),
    ("r_shoulder_pan_joint", -0.5),
    ("r_shoulder_lift_joint", 0.3),
    ("r_upper_arm_roll_joint", -1.0),
    ("r_elbow_flex_joint", -1.2),
    ("r_forearm_roll_joint", 0.7),
    ("r_wrist_flex_joint", -0.9),
    ("r_wrist_roll_joint", 1.1),
];
const R_TEST_ROWS: [[f64; 3]; 3] =
    [[0.133006, -0.984576, -0.113661], [0.380338, 0.156604, -0.911492], [0.915233, 0.078004, 0.395301]];

#[test]
fn real_pr2_fk_matches_reference() {
    let m = RobotModel::from_urdf_file(data("pr2_moveit_resources.urdf")).unwrap();
    for (tip, y) in [("r_gripper_tool_frame", -0.188), ("l_gripper_tool_frame", 0.188)] {
        let c = Chain::new(&m, "base_link", tip, &ChainOptions::default()).unwrap();
        assert_eq!(c.dof(), 8, "torso + 7 arm joints");
        assert_pose(&c.fk(&[0.0; 8]), [0.951, y, 0.739675], I3);
    }
    let c = Chain::new(&m, "base_footprint", "r_gripper_tool_frame", &ChainOptions::default()).unwrap();
    assert_pose(&c.fk(&set(&c, &R_TEST)), [0.657193, -0.205928, 1.157265], R_TEST_ROWS);
}

#[test]
fn our_pr2_matches_the_facts_and_the_real_file() {
    let ours = RobotModel::pr2();
    let real = RobotModel::from_urdf_file(data("pr2_moveit_resources.urdf")).unwrap();
    let c = Chain::new(&ours, "base_link", "r_gripper_tool_frame", &ChainOptions::default()).unwrap();
    assert_pose(&c.fk(&set(&c, &R_TEST)), [0.657193, -0.205928, 1.106265], R_TEST_ROWS);
    let l = Chain::new(&ours, "base_link", "l_gripper_tool_frame", &ChainOptions::default()).unwrap();
    let lq = set(
        &l,
        &[
            ("torso_lift_joint", 0.1),
            ("l_shoulder_pan_joint", 0.6),
            ("l_shoulder_lift_joint", 0.2),
            ("l_upper_arm_roll_joint", 1.2),
            ("l_elbow_flex_joint", -1.5),
            ("l_forearm_roll_joint", -0.4),
            ("l_wrist_flex_joint", -0.6),
        ],
    );
    assert_pose(
        &l.fk(&lq),
        [0.583577, 0.102413, 0.977005],
        [[0.119938, 0.250382, -0.960689], [-0.792657, 0.606788, 0.059185], [0.597754, 0.754398, 0.271244]],
    );
    // The Kinect optical frame at all-zero joints (docs/pr2.md, Reference poses).
    let cam = Chain::new(&ours, "base_link", "head_mount_kinect_rgb_optical_frame", &ChainOptions::default()).unwrap();
    let t = cam.fk(&vec![0.0; cam.dof()]);
    let p = t.translation.vector;
    assert!((p - nalgebra::Vector3::new(-0.146137, -0.0175, 1.413078)).norm() < 1e-5, "{p}");
    assert!((t.rotation * nalgebra::Vector3::z() - nalgebra::Vector3::x()).norm() < 1e-9);
    // Right and left arms agree with the real file's chains at random joint values.
    let mut rng = Pcg64Mcg::seed_from_u64(7);
    for tip in ["r_gripper_tool_frame", "l_gripper_tool_frame"] {
        let a = Chain::new(&ours, "base_link", tip, &ChainOptions::default()).unwrap();
        let b = Chain::new(&real, "base_link", tip, &ChainOptions::default()).unwrap();
        assert_eq!(
            a.joints.iter().map(|j| &j.name).collect::<Vec<_>>(),
            b.joints.iter().map(|j| &j.name).collect::<Vec<_>>()
        );
        for (ja, jb) in a.joints.iter().zip(&b.joints) {
            assert_eq!((ja.lower, ja.upper, ja.velocity), (jb.lower, jb.upper, jb.velocity), "{}", ja.name);
        }
        for _ in 0..200 {
            let q = a.random_config(&mut rng);
            let e = pose_error(&a.fk(&q), &b.fk(&q));
            assert!(e.norm() < 1e-9, "{tip} at {q:?}: {e}");
        }
    }
}

#[test]
fn jacobian_matches_finite_differences() {
    let mut rng = Pcg64Mcg::seed_from_u64(3);
    let models = [
        (RobotModel::pr2(), "base_link", "r_gripper_tool_frame"),
        (RobotModel::from_urdf_file(data("panda.urdf")).unwrap(), "panda_link0", "panda_hand_tcp"),
        (RobotModel::from_urdf_file(data("ur5_robot.urdf")).unwrap(), "base_link", "tool0"),
    ];
    for (m, base, tip) in &models {
        let c = Chain::new(m, base, tip, &ChainOptions::default()).unwrap();
        for _ in 0..20 {
            let q = c.random_config(&mut rng);
            let fk = c.fk_full(&q);
            let j = c.jacobian(&fk);
            let h = 1e-6;
            for k in 0..c.dof() {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[k] += h;
                qm[k] -= h;
                // Central difference of the pose, as (translation, rotation vector) in base.
                let d = pose_error(&c.fk(&qm), &c.fk(&qp)) / (2.0 * h);
                let col = j.column(k);
                assert!((d - col).norm() < 1e-5, "{tip} joint {k}: fd {d} vs {col}");
            }
        }
    }
}

#[test]
fn mimic_on_chain_and_locked_joints() {
    let m = RobotModel::pr2();
    // The right finger mimics the left: a chain through it has the left finger as a variable?
    // No: l_finger_joint is off this chain, so the mimic is held at the source's value (locked).
    let c = Chain::new(
        &m,
        "r_gripper_palm_link",
        "r_gripper_r_finger_tip_link",
        &ChainOptions { locked: vec![("r_gripper_l_finger_joint".into(), 0.3)], soft_limits: false },
    )
    .unwrap();
    assert_eq!(c.dof(), 0);
    let poses = m.link_poses(&{
        let mut v = vec![0.0; m.joints.len()];
        v[m.joint_index("r_gripper_l_finger_joint").unwrap()] = 0.3;
        v
    });
    let palm = poses[m.link_index("r_gripper_palm_link").unwrap()];
    let tip = poses[m.link_index("r_gripper_r_finger_tip_link").unwrap()];
    assert!(pose_error(&(palm.inverse() * tip), &c.fk(&[])).norm() < 1e-12);
    // Locking the torso removes it from the variables and shifts the tool by its value.
    let free = Chain::new(&m, "base_link", "r_gripper_tool_frame", &ChainOptions::default()).unwrap();
    let locked = Chain::new(
        &m,
        "base_link",
        "r_gripper_tool_frame",
        &ChainOptions { locked: vec![("torso_lift_joint".into(), 0.2)], soft_limits: true },
    )
    .unwrap();
    assert_eq!((free.dof(), locked.dof()), (8, 7));
    let mut q8 = vec![0.0; 8];
    q8[0] = 0.2;
    assert!(pose_error(&free.fk(&q8), &locked.fk(&[0.0; 7])).norm() < 1e-12);
    // Soft limits are inside the hard ones.
    assert!(locked.joints[0].lower > free.joints[1].lower);
}

#[test]
fn bad_models_and_chains_are_errors_not_panics() {
    assert!(RobotModel::from_urdf_str("<robot name='x'><link name='a'/><link name='b'/></robot>").is_err());
    assert!(RobotModel::from_urdf_str("not xml").is_err());
    let two_parents = "<robot name='x'><link name='a'/><link name='b'/><link name='c'/>\
        <joint name='j1' type='fixed'><parent link='a'/><child link='c'/></joint>\
        <joint name='j2' type='fixed'><parent link='b'/><child link='c'/></joint></robot>";
    assert!(RobotModel::from_urdf_str(two_parents).is_err());
    let m = RobotModel::pr2();
    assert!(Chain::new(&m, "base_link", "nope", &ChainOptions::default()).is_err());
    // The left gripper is not below the right arm.
    assert!(Chain::new(&m, "r_shoulder_pan_link", "l_gripper_tool_frame", &ChainOptions::default()).is_err());
    let c = Chain::new(&m, "base_link", "r_gripper_tool_frame", &ChainOptions::default()).unwrap();
    let err = c.check_config("goal.joint_positions", &[0.0, 0.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0]).unwrap_err();
    assert!(err.to_string().contains("goal.joint_positions[4]"), "{err}");
    assert!(c.check_config("q", &[f64::NAN; 8]).is_err());
    assert!(c.check_config("q", &[0.0; 3]).is_err());
}
