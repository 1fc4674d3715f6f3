<?xml version="1.0"?>
<!-- A user's robot: a two-link arm on a fixed base, shoulder about y, elbow about y, with a visual-only tool
     frame, joint damping and effort limits. Not one of simxval's built-in plants. -->
<robot name="two_link_arm">
  <link name="base_link">
    <visual>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
    </visual>
  </link>
  <joint name="shoulder" type="revolute">
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="upper_arm"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="30" velocity="10"/>
    <dynamics damping="0.05" friction="0"/>
  </joint>
  <link name="upper_arm">
    <inertial>
      <origin xyz="0.18 0.0 0.01" rpy="0 0.1 0"/>
      <mass value="1.6"/>
      <inertia ixx="0.0021" ixy="0.0001" ixz="0.0002" iyy="0.0195" iyz="0.0" izz="0.0188"/>
    </inertial>
    <visual>
      <origin xyz="0.18 0 0" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.03" length="0.36"/></geometry>
    </visual>
  </link>
  <joint name="elbow" type="revolute">
    <origin xyz="0.36 0 0" rpy="0 0 0"/>
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" effort="15" velocity="12"/>
    <dynamics damping="0.02" friction="0"/>
  </joint>
  <link name="forearm">
    <inertial>
      <origin xyz="0.14 0.005 0.0" rpy="0.05 0 0"/>
      <mass value="0.9"/>
      <inertia ixx="0.0009" ixy="0.0" ixz="0.0001" iyy="0.0072" iyz="0.0" izz="0.0068"/>
    </inertial>
  </link>
  <joint name="tool_joint" type="fixed">
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <parent link="forearm"/>
    <child link="tool"/>
  </joint>
  <link name="tool">
    <inertial>
      <origin xyz="0.02 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
</robot>
