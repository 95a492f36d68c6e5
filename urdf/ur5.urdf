<?xml version="1.0"?>
<!--
  UR5 (CB3) robot description for magdrake, written from published parameters; see README.md
  beside this file for every number's source. Link frames are chosen so that the pose of tool0
  in base_link equals the standard-DH product
      T_06(q) = prod_i Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)
  exactly: each link frame is its parent DH frame rotated by its joint angle about z, and each
  joint origin is the fixed part Tz(d_i) Tx(a_i) Rx(alpha_i) of the previous DH transform,
  i.e. xyz = (a_i, 0, d_i), rpy = (alpha_i, 0, 0). All joint axes are the child frame's z.
  Inertias are solid-cylinder approximations about the published centres of mass (the
  inertial frame's z is the cylinder axis). Geometry is primitive (cylinders), roughly the
  real size. SI units.
-->
<robot name="ur5" xmlns:drake="http://drake.mit.edu">

  <material name="ur_grey"><color rgba="0.75 0.75 0.75 1"/></material>
  <material name="ur_blue"><color rgba="0.38 0.58 0.77 1"/></material>
  <material name="ur_dark"><color rgba="0.2 0.2 0.2 1"/></material>

  <!-- DH frame 0: mounting surface of the base, z up along the shoulder_pan axis. -->
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <mass value="4.0"/>
      <!-- solid cylinder r = 0.075, L = 0.05 -->
      <inertia ixx="0.006458333333" ixy="0" ixz="0" iyy="0.006458333333" iyz="0" izz="0.01125"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.05"/></geometry>
      <material name="ur_dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.05"/></geometry>
    </collision>
  </link>

  <!-- Link frame = DH frame 0 rotated by q1 about z. DH frame 1 at (0, 0, d1), rpy (pi/2, 0, 0). -->
  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 -0.00193 0.063549" rpy="0 0 0"/>
      <mass value="3.7"/>
      <!-- solid cylinder r = 0.06, L = 0.15 along link z -->
      <inertia ixx="0.0102675" ixy="0" ixz="0" iyy="0.0102675" iyz="0" izz="0.00666"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0775" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.055"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.089159" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0775" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.055"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.089159" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </collision>
  </link>

  <!-- Link frame = DH frame 1 rotated by q2. Elbow (DH frame 2) at (a2, 0, 0) = (-0.425, 0, 0).
       The tube sits 0.13585 m along the joint axis (offsets along parallel axes collapse into d4). -->
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="-0.2125 0 0.11336" rpy="0 1.5707963267948966 0"/>
      <mass value="8.393"/>
      <!-- solid cylinder r = 0.06, L = 0.425 along link x -->
      <inertia ixx="0.1338858354" ixy="0" ixz="0" iyy="0.1338858354" iyz="0" izz="0.0151074"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.13585" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <visual>
      <origin xyz="-0.2125 0 0.13585" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.045" length="0.305"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <visual>
      <origin xyz="-0.425 0 0.13585" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.12"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.13585" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.2125 0 0.13585" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.045" length="0.305"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.425 0 0.13585" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.12"/></geometry>
    </collision>
  </link>

  <!-- Link frame = DH frame 2 rotated by q3. Wrist 1 (DH frame 3) at (a3, 0, 0) = (-0.39225, 0, 0). -->
  <link name="forearm_link">
    <inertial>
      <origin xyz="-0.24225 0 0.0265" rpy="0 1.5707963267948966 0"/>
      <mass value="2.275"/>
      <!-- solid cylinder r = 0.05, L = 0.39225 along link x -->
      <inertia ixx="0.03059117852" ixy="0" ixz="0" iyy="0.03059117852" iyz="0" izz="0.00284375"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0165" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <visual>
      <origin xyz="-0.196125 0 0.0165" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.038" length="0.30225"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <visual>
      <origin xyz="-0.39225 0 0.0165" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0165" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.196125 0 0.0165" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.038" length="0.30225"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.39225 0 0.0165" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
    </collision>
  </link>

  <!-- Link frame = DH frame 3 rotated by q4. DH frame 4 at (0, 0, d4), rpy (pi/2, 0, 0):
       the wrist 2 axis is the link's -y. -->
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 -0.01634 0.10735" rpy="1.5707963267948966 0 0"/>
      <mass value="1.219"/>
      <!-- solid cylinder r = 0.045, L = 0.12 along the wrist 2 axis -->
      <inertia ixx="0.00207991875" ixy="0" ixz="0" iyy="0.00207991875" iyz="0" izz="0.0012342375"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0825" rpy="0 0 0"/>
      <geometry><cylinder radius="0.038" length="0.035"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.10915" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0825" rpy="0 0 0"/>
      <geometry><cylinder radius="0.038" length="0.035"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.10915" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
    </collision>
  </link>

  <!-- Link frame = DH frame 4 rotated by q5. DH frame 5 at (0, 0, d5), rpy (-pi/2, 0, 0):
       the wrist 3 axis is the link's +y. -->
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0.01634 0.09285" rpy="1.5707963267948966 0 0"/>
      <mass value="1.219"/>
      <!-- solid cylinder r = 0.045, L = 0.12 along the wrist 3 axis -->
      <inertia ixx="0.00207991875" ixy="0" ixz="0" iyy="0.00207991875" iyz="0" izz="0.0012342375"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0475" rpy="0 0 0"/>
      <geometry><cylinder radius="0.038" length="0.005"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.09465" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.09465" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
    </collision>
  </link>

  <!-- Link frame = DH frame 5 rotated by q6. The flange (tool0 = DH frame 6) is at (0, 0, d6). -->
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0 0.081141" rpy="0 0 0"/>
      <mass value="0.1879"/>
      <!-- solid cylinder r = 0.0375, L = 0.0345 along link z -->
      <inertia ixx="8.4695925e-05" ixy="0" ixz="0" iyy="8.4695925e-05" iyz="0" izz="0.0001321171875"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.06505" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0375" length="0.0345"/></geometry>
      <material name="ur_dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.06505" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0375" length="0.0345"/></geometry>
    </collision>
  </link>

  <!-- Tool flange frame (DH frame 6); massless, welded to wrist_3_link. -->
  <link name="tool0"/>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.141592653589793"/>
  </joint>

  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0.089159" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.141592653589793"/>
  </joint>

  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.141592653589793"/>
  </joint>

  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.39225 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.141592653589793"/>
  </joint>

  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0 0.10915" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.141592653589793"/>
  </joint>

  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.141592653589793"/>
  </joint>

  <joint name="tool0_fixed_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.0823" rpy="0 0 0"/>
  </joint>

  <!-- One actuator per joint; Drake takes each actuator's effort limit from its joint's limit. -->
  <transmission name="shoulder_pan_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder_pan_joint"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="shoulder_pan_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="shoulder_lift_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder_lift_joint"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="shoulder_lift_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="elbow_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="elbow_joint"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="elbow_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="wrist_1_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="wrist_1_joint"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="wrist_1_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="wrist_2_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="wrist_2_joint"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="wrist_2_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="wrist_3_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="wrist_3_joint"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="wrist_3_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>

  <!-- The primitive shapes are coarse: ignore self-contact between the arm's own links
       (adjacent links are filtered by Drake anyway). Contact with everything else stays on. -->
  <drake:collision_filter_group name="ur5_links">
    <drake:member link="base_link"/>
    <drake:member link="shoulder_link"/>
    <drake:member link="upper_arm_link"/>
    <drake:member link="forearm_link"/>
    <drake:member link="wrist_1_link"/>
    <drake:member link="wrist_2_link"/>
    <drake:member link="wrist_3_link"/>
    <drake:ignored_collision_filter_group name="ur5_links"/>
  </drake:collision_filter_group>
</robot>
