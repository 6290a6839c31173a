<?xml version="1.0"?>
<!-- Surrogate's PR2 model, written from notes/pr2_facts.md (numbers from PR2/pr2_common
     pr2_description 1.13.1, cross-checked against moveit_resources). Kinematics, limits and
     velocity limits follow upstream; collision geometry is our own set of boxes, cylinders and
     spheres sized to enclose the real links (no meshes). Generated; see urdf/README.md. -->
<robot name="pr2">
  <link name="base_footprint">
  </link>
  <link name="base_link">
    <inertial><mass value="116"/><origin xyz="-0.061 0 0.15"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0.135" rpy="0 0 0"/><geometry><box size="0.66 0.66 0.27"/></geometry></collision>
    <collision><origin xyz="-0.16 0 0.52" rpy="0 0 0"/><geometry><box size="0.3 0.3 0.5"/></geometry></collision>
  </link>
  <joint name="base_footprint_joint" type="fixed">
    <parent link="base_footprint"/>
    <child link="base_link"/>
    <origin xyz="0 0 0.051" rpy="0 0 0"/>
  </joint>
  <link name="torso_lift_link">
    <inertial><mass value="36.248046"/><origin xyz="-0.1 0 -0.0885"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="-0.13 0 -0.12" rpy="0 0 0"/><geometry><box size="0.28 0.3 0.42"/></geometry></collision>
    <collision><origin xyz="-0.05 0 0.22" rpy="0 0 0"/><geometry><box size="0.16 0.16 0.12"/></geometry></collision>
  </link>
  <joint name="torso_lift_joint" type="prismatic">
    <parent link="base_link"/>
    <child link="torso_lift_link"/>
    <origin xyz="-0.05 0 0.739675" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.33" effort="10000" velocity="0.013"/>
    <safety_controller soft_lower_limit="0.0115" soft_upper_limit="0.325" k_position="100" k_velocity="2000000"/>
    <dynamics damping="20000"/>
  </joint>
  <link name="head_pan_link">
    <inertial><mass value="6.339"/><origin xyz="0.01 0 0.09"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0.07" rpy="0 0 0"/><geometry><cylinder radius="0.05" length="0.12"/></geometry></collision>
  </link>
  <joint name="head_pan_joint" type="revolute">
    <parent link="torso_lift_link"/>
    <child link="head_pan_link"/>
    <origin xyz="-0.01707 0 0.38145" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.007" upper="3.007" effort="2.645" velocity="6"/>
    <safety_controller soft_lower_limit="-2.857" soft_upper_limit="2.857" k_position="2" k_velocity="0.1"/>
    <dynamics damping="0.5"/>
  </joint>
  <link name="head_tilt_link">
    <inertial><mass value="4.479"/><origin xyz="0 0 0.05"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.02 0 0.04" rpy="0 0 0"/><geometry><box size="0.22 0.3 0.14"/></geometry></collision>
  </link>
  <joint name="head_tilt_joint" type="revolute">
    <parent link="head_pan_link"/>
    <child link="head_tilt_link"/>
    <origin xyz="0.068 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.471238" upper="1.39626" effort="18" velocity="5"/>
    <safety_controller soft_lower_limit="-0.3712" soft_upper_limit="1.29626" k_position="100" k_velocity="3"/>
    <dynamics damping="10"/>
  </joint>
  <link name="head_plate_frame">
  </link>
  <joint name="head_plate_frame_joint" type="fixed">
    <parent link="head_tilt_link"/>
    <child link="head_plate_frame"/>
    <origin xyz="0.0232 0 0.0645" rpy="0 0 0"/>
  </joint>
  <link name="head_mount_link">
    <inertial><mass value="0.5"/><origin xyz="0 0 0.05"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="-0.02 0 0.12" rpy="0 0 0"/><geometry><box size="0.12 0.3 0.08"/></geometry></collision>
  </link>
  <joint name="head_mount_joint" type="fixed">
    <parent link="head_plate_frame"/>
    <child link="head_mount_link"/>
    <origin xyz="-0.138 0 0.091" rpy="0 0 0"/>
  </joint>
  <link name="head_mount_kinect_ir_link">
  </link>
  <joint name="head_mount_kinect_ir_joint" type="fixed">
    <parent link="head_mount_link"/>
    <child link="head_mount_kinect_ir_link"/>
    <origin xyz="-0.032267 0.0125 0.136453" rpy="0 0 0"/>
  </joint>
  <link name="head_mount_kinect_rgb_link">
  </link>
  <joint name="head_mount_kinect_rgb_joint" type="fixed">
    <parent link="head_mount_kinect_ir_link"/>
    <child link="head_mount_kinect_rgb_link"/>
    <origin xyz="0 -0.03 0" rpy="0 0 0"/>
  </joint>
  <link name="head_mount_kinect_ir_optical_frame">
  </link>
  <joint name="head_mount_kinect_ir_optical_frame_joint" type="fixed">
    <parent link="head_mount_kinect_ir_link"/>
    <child link="head_mount_kinect_ir_optical_frame"/>
    <origin xyz="0 0.01 0" rpy="-1.57079632679 0 -1.57079632679"/>
  </joint>
  <link name="head_mount_kinect_rgb_optical_frame">
  </link>
  <joint name="head_mount_kinect_rgb_optical_frame_joint" type="fixed">
    <parent link="head_mount_kinect_rgb_link"/>
    <child link="head_mount_kinect_rgb_optical_frame"/>
    <origin xyz="0 0 0" rpy="-1.57079632679 0 -1.57079632679"/>
  </joint>
  <link name="r_shoulder_pan_link">
    <inertial><mass value="25.799322"/><origin xyz="-0.001201 0.024513 -0.098231"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="-0.01 0 -0.13" rpy="0 0 0"/><geometry><cylinder radius="0.1" length="0.42"/></geometry></collision>
  </link>
  <joint name="r_shoulder_pan_joint" type="revolute">
    <parent link="torso_lift_link"/>
    <child link="r_shoulder_pan_link"/>
    <origin xyz="0 -0.188 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.2853981634" upper="0.714601836603" effort="30" velocity="2.088"/>
    <safety_controller soft_lower_limit="-2.1353981634" soft_upper_limit="0.564601836603" k_position="100" k_velocity="10"/>
    <dynamics damping="10"/>
  </joint>
  <link name="r_shoulder_lift_link">
    <inertial><mass value="2.74988"/><origin xyz="0.02195 -0.02664 -0.03127"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.09"/></geometry></collision>
  </link>
  <joint name="r_shoulder_lift_joint" type="revolute">
    <parent link="r_shoulder_pan_link"/>
    <child link="r_shoulder_lift_link"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.5236" upper="1.3963" effort="30" velocity="2.082"/>
    <safety_controller soft_lower_limit="-0.3536" soft_upper_limit="1.2963" k_position="100" k_velocity="10"/>
    <dynamics damping="10"/>
  </joint>
  <link name="r_upper_arm_roll_link">
    <inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="r_upper_arm_roll_joint" type="revolute">
    <parent link="r_shoulder_lift_link"/>
    <child link="r_upper_arm_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.9" upper="0.8" effort="30" velocity="3.27"/>
    <safety_controller soft_lower_limit="-3.75" soft_upper_limit="0.65" k_position="100" k_velocity="2"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="r_upper_arm_link">
    <inertial><mass value="6.01769"/><origin xyz="0.21398 -0.01621 -0.0002"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.21 0 0" rpy="0 0 0"/><geometry><box size="0.26 0.12 0.12"/></geometry></collision>
    <collision><origin xyz="0.36 0 0" rpy="1.57079632679 0 0"/><geometry><cylinder radius="0.06" length="0.1"/></geometry></collision>
  </link>
  <joint name="r_upper_arm_joint" type="fixed">
    <parent link="r_upper_arm_roll_link"/>
    <child link="r_upper_arm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="r_elbow_flex_link">
    <inertial><mass value="1.90327"/><origin xyz="0.01014 0.00032 -0.01211"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.065"/></geometry></collision>
  </link>
  <joint name="r_elbow_flex_joint" type="revolute">
    <parent link="r_upper_arm_link"/>
    <child link="r_elbow_flex_link"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.3213" upper="0" effort="30" velocity="3.3"/>
    <safety_controller soft_lower_limit="-2.1213" soft_upper_limit="-0.15" k_position="100" k_velocity="3"/>
    <dynamics damping="1"/>
  </joint>
  <link name="r_forearm_roll_link">
    <inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="r_forearm_roll_joint" type="continuous">
    <parent link="r_elbow_flex_link"/>
    <child link="r_forearm_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="30" velocity="3.6"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="r_forearm_link">
    <inertial><mass value="2.57968"/><origin xyz="0.18791 -0.00017 -0.00912"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.17 0 0" rpy="0 0 0"/><geometry><box size="0.2 0.09 0.09"/></geometry></collision>
  </link>
  <joint name="r_forearm_joint" type="fixed">
    <parent link="r_forearm_roll_link"/>
    <child link="r_forearm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="r_wrist_flex_link">
    <inertial><mass value="0.61402"/><origin xyz="-0.00157 0 -0.00075"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.045"/></geometry></collision>
  </link>
  <joint name="r_wrist_flex_joint" type="revolute">
    <parent link="r_forearm_link"/>
    <child link="r_wrist_flex_link"/>
    <origin xyz="0.321 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.18" upper="0" effort="10" velocity="3.078"/>
    <safety_controller soft_lower_limit="-2" soft_upper_limit="-0.1" k_position="20" k_velocity="4"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="r_wrist_roll_link">
    <inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="r_wrist_roll_joint" type="continuous">
    <parent link="r_wrist_flex_link"/>
    <child link="r_wrist_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="10" velocity="3.6"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="r_gripper_palm_link">
    <inertial><mass value="0.58007"/><origin xyz="0.06623 0.00053 -0.00119"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.045 0 0" rpy="0 0 0"/><geometry><box size="0.07 0.08 0.05"/></geometry></collision>
  </link>
  <joint name="r_gripper_palm_joint" type="fixed">
    <parent link="r_wrist_roll_link"/>
    <child link="r_gripper_palm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="r_gripper_l_finger_link">
    <inertial><mass value="0.17126"/><origin xyz="0.03598 0.0173 -0.00164"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.045 0.005 0" rpy="0 0 0"/><geometry><box size="0.08 0.02 0.025"/></geometry></collision>
  </link>
  <joint name="r_gripper_l_finger_joint" type="revolute">
    <parent link="r_gripper_palm_link"/>
    <child link="r_gripper_l_finger_link"/>
    <origin xyz="0.07691 0.01 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.548" effort="1000" velocity="0.5"/>
    <dynamics damping="0.02"/>
  </joint>
  <link name="r_gripper_r_finger_link">
    <inertial><mass value="0.17389"/><origin xyz="0.03576 -0.01736 -0.00095"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.045 -0.005 0" rpy="0 0 0"/><geometry><box size="0.08 0.02 0.025"/></geometry></collision>
  </link>
  <joint name="r_gripper_r_finger_joint" type="revolute">
    <parent link="r_gripper_palm_link"/>
    <child link="r_gripper_r_finger_link"/>
    <origin xyz="0.07691 -0.01 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="0.548" effort="1000" velocity="0.5"/>
    <dynamics damping="0.02"/>
    <mimic joint="r_gripper_l_finger_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="r_gripper_l_finger_tip_link">
    <inertial><mass value="0.04419"/><origin xyz="0.00423 0.00284 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.012 -0.004 0" rpy="0 0 0"/><geometry><box size="0.035 0.012 0.02"/></geometry></collision>
  </link>
  <joint name="r_gripper_l_finger_tip_joint" type="revolute">
    <parent link="r_gripper_l_finger_link"/>
    <child link="r_gripper_l_finger_tip_link"/>
    <origin xyz="0.09137 0.00495 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="0.548" effort="1000" velocity="0.5"/>
    <dynamics damping="0.001"/>
    <mimic joint="r_gripper_l_finger_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="r_gripper_r_finger_tip_link">
    <inertial><mass value="0.04419"/><origin xyz="0.00423 -0.00284 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.012 0.004 0" rpy="0 0 0"/><geometry><box size="0.035 0.012 0.02"/></geometry></collision>
  </link>
  <joint name="r_gripper_r_finger_tip_joint" type="revolute">
    <parent link="r_gripper_r_finger_link"/>
    <child link="r_gripper_r_finger_tip_link"/>
    <origin xyz="0.09137 -0.00495 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.548" effort="1000" velocity="0.5"/>
    <dynamics damping="0.001"/>
    <mimic joint="r_gripper_l_finger_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="r_gripper_tool_frame">
  </link>
  <joint name="r_gripper_tool_joint" type="fixed">
    <parent link="r_gripper_palm_link"/>
    <child link="r_gripper_tool_frame"/>
    <origin xyz="0.18 0 0" rpy="0 0 0"/>
  </joint>
  <link name="l_shoulder_pan_link">
    <inertial><mass value="25.799322"/><origin xyz="-0.001201 -0.024513 -0.098231"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="-0.01 0 -0.13" rpy="0 0 0"/><geometry><cylinder radius="0.1" length="0.42"/></geometry></collision>
  </link>
  <joint name="l_shoulder_pan_joint" type="revolute">
    <parent link="torso_lift_link"/>
    <child link="l_shoulder_pan_link"/>
    <origin xyz="0 0.188 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.714601836603" upper="2.2853981634" effort="30" velocity="2.088"/>
    <safety_controller soft_lower_limit="-0.564601836603" soft_upper_limit="2.1353981634" k_position="100" k_velocity="10"/>
    <dynamics damping="10"/>
  </joint>
  <link name="l_shoulder_lift_link">
    <inertial><mass value="2.74988"/><origin xyz="0.02195 -0.02664 -0.03127"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.09"/></geometry></collision>
  </link>
  <joint name="l_shoulder_lift_joint" type="revolute">
    <parent link="l_shoulder_pan_link"/>
    <child link="l_shoulder_lift_link"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.5236" upper="1.3963" effort="30" velocity="2.082"/>
    <safety_controller soft_lower_limit="-0.3536" soft_upper_limit="1.2963" k_position="100" k_velocity="10"/>
    <dynamics damping="10"/>
  </joint>
  <link name="l_upper_arm_roll_link">
    <inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="l_upper_arm_roll_joint" type="revolute">
    <parent link="l_shoulder_lift_link"/>
    <child link="l_upper_arm_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.8" upper="3.9" effort="30" velocity="3.27"/>
    <safety_controller soft_lower_limit="-0.65" soft_upper_limit="3.75" k_position="100" k_velocity="2"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="l_upper_arm_link">
    <inertial><mass value="6.01769"/><origin xyz="0.21398 0.01621 -0.0002"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.21 0 0" rpy="0 0 0"/><geometry><box size="0.26 0.12 0.12"/></geometry></collision>
    <collision><origin xyz="0.36 0 0" rpy="1.57079632679 0 0"/><geometry><cylinder radius="0.06" length="0.1"/></geometry></collision>
  </link>
  <joint name="l_upper_arm_joint" type="fixed">
    <parent link="l_upper_arm_roll_link"/>
    <child link="l_upper_arm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="l_elbow_flex_link">
    <inertial><mass value="1.90327"/><origin xyz="0.01014 0.00032 -0.01211"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.065"/></geometry></collision>
  </link>
  <joint name="l_elbow_flex_joint" type="revolute">
    <parent link="l_upper_arm_link"/>
    <child link="l_elbow_flex_link"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.3213" upper="0" effort="30" velocity="3.3"/>
    <safety_controller soft_lower_limit="-2.1213" soft_upper_limit="-0.15" k_position="100" k_velocity="3"/>
    <dynamics damping="1"/>
  </joint>
  <link name="l_forearm_roll_link">
    <inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="l_forearm_roll_joint" type="continuous">
    <parent link="l_elbow_flex_link"/>
    <child link="l_forearm_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="30" velocity="3.6"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="l_forearm_link">
    <inertial><mass value="2.57968"/><origin xyz="0.18791 -0.00017 -0.00912"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.17 0 0" rpy="0 0 0"/><geometry><box size="0.2 0.09 0.09"/></geometry></collision>
  </link>
  <joint name="l_forearm_joint" type="fixed">
    <parent link="l_forearm_roll_link"/>
    <child link="l_forearm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="l_wrist_flex_link">
    <inertial><mass value="0.61402"/><origin xyz="-0.00157 0 -0.00075"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.045"/></geometry></collision>
  </link>
  <joint name="l_wrist_flex_joint" type="revolute">
    <parent link="l_forearm_link"/>
    <child link="l_wrist_flex_link"/>
    <origin xyz="0.321 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.18" upper="0" effort="10" velocity="3.078"/>
    <safety_controller soft_lower_limit="-2" soft_upper_limit="-0.1" k_position="20" k_velocity="4"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="l_wrist_roll_link">
    <inertial><mass value="0.1"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="l_wrist_roll_joint" type="continuous">
    <parent link="l_wrist_flex_link"/>
    <child link="l_wrist_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="10" velocity="3.6"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="l_gripper_palm_link">
    <inertial><mass value="0.58007"/><origin xyz="0.06623 0.00053 -0.00119"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.045 0 0" rpy="0 0 0"/><geometry><box size="0.07 0.08 0.05"/></geometry></collision>
  </link>
  <joint name="l_gripper_palm_joint" type="fixed">
    <parent link="l_wrist_roll_link"/>
    <child link="l_gripper_palm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="l_gripper_l_finger_link">
    <inertial><mass value="0.17126"/><origin xyz="0.03598 0.0173 -0.00164"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.045 0.005 0" rpy="0 0 0"/><geometry><box size="0.08 0.02 0.025"/></geometry></collision>
  </link>
  <joint name="l_gripper_l_finger_joint" type="revolute">
    <parent link="l_gripper_palm_link"/>
    <child link="l_gripper_l_finger_link"/>
    <origin xyz="0.07691 0.01 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.548" effort="1000" velocity="0.5"/>
    <dynamics damping="0.02"/>
  </joint>
  <link name="l_gripper_r_finger_link">
    <inertial><mass value="0.17389"/><origin xyz="0.03576 -0.01736 -0.00095"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.045 -0.005 0" rpy="0 0 0"/><geometry><box size="0.08 0.02 0.025"/></geometry></collision>
  </link>
  <joint name="l_gripper_r_finger_joint" type="revolute">
    <parent link="l_gripper_palm_link"/>
    <child link="l_gripper_r_finger_link"/>
    <origin xyz="0.07691 -0.01 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="0.548" effort="1000" velocity="0.5"/>
    <dynamics damping="0.02"/>
    <mimic joint="l_gripper_l_finger_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="l_gripper_l_finger_tip_link">
    <inertial><mass value="0.04419"/><origin xyz="0.00423 0.00284 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.012 -0.004 0" rpy="0 0 0"/><geometry><box size="0.035 0.012 0.02"/></geometry></collision>
  </link>
  <joint name="l_gripper_l_finger_tip_joint" type="revolute">
    <parent link="l_gripper_l_finger_link"/>
    <child link="l_gripper_l_finger_tip_link"/>
    <origin xyz="0.09137 0.00495 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="0.548" effort="1000" velocity="0.5"/>
    <dynamics damping="0.001"/>
    <mimic joint="l_gripper_l_finger_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="l_gripper_r_finger_tip_link">
    <inertial><mass value="0.04419"/><origin xyz="0.00423 -0.00284 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0.012 0.004 0" rpy="0 0 0"/><geometry><box size="0.035 0.012 0.02"/></geometry></collision>
  </link>
  <joint name="l_gripper_r_finger_tip_joint" type="revolute">
    <parent link="l_gripper_r_finger_link"/>
    <child link="l_gripper_r_finger_tip_link"/>
    <origin xyz="0.09137 -0.00495 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.548" effort="1000" velocity="0.5"/>
    <dynamics damping="0.001"/>
    <mimic joint="l_gripper_l_finger_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="l_gripper_tool_frame">
  </link>
  <joint name="l_gripper_tool_joint" type="fixed">
    <parent link="l_gripper_palm_link"/>
    <child link="l_gripper_tool_frame"/>
    <origin xyz="0.18 0 0" rpy="0 0 0"/>
  </joint>
</robot>
