<?xml version="1.0"?>
<!-- Franka Emika Panda for mmvae-sim, written from Franka's published kinematic parameters
     (modified DH table and joint limits of the FCI documentation, "Robot and interface
     specifications"). Collision shapes are simplified primitives; masses are approximate
     (the simulated arm is gravity-compensated, as the real controller is). -->
<robot name="panda">
  <link name="panda_link0">
    <inertial><origin xyz="0 0 0.05"/><mass value="3.0"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>
    <collision><origin xyz="0 0 0.07"/><geometry><capsule radius="0.07" length="0.06"/></geometry></collision>
  </link>
  <link name="panda_link1">
    <inertial><origin xyz="0 -0.03 -0.1"/><mass value="2.7"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 -0.12"/><geometry><capsule radius="0.06" length="0.12"/></geometry></collision>
  </link>
  <link name="panda_link2">
    <inertial><origin xyz="0 -0.07 0.03"/><mass value="2.7"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.02"/></inertial>
    <collision><origin xyz="0 -0.09 0" rpy="1.5707963267948966 0 0"/><geometry><capsule radius="0.06" length="0.12"/></geometry></collision>
  </link>
  <link name="panda_link3">
    <inertial><origin xyz="0.04 0.02 -0.07"/><mass value="2.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 -0.08"/><geometry><capsule radius="0.06" length="0.1"/></geometry></collision>
  </link>
  <link name="panda_link4">
    <inertial><origin xyz="-0.05 0.1 0.03"/><mass value="2.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="-0.04 0.07 0" rpy="1.5707963267948966 0 0"/><geometry><capsule radius="0.06" length="0.1"/></geometry></collision>
  </link>
  <link name="panda_link5">
    <inertial><origin xyz="0 0.04 -0.1"/><mass value="1.8"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.005"/></inertial>
    <collision><origin xyz="0 0.04 -0.15"/><geometry><capsule radius="0.05" length="0.16"/></geometry></collision>
  </link>
  <link name="panda_link6">
    <inertial><origin xyz="0.06 -0.01 0.01"/><mass value="1.2"/><inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.005"/></inertial>
    <collision><origin xyz="0.04 0 0" rpy="0 1.5707963267948966 0"/><geometry><capsule radius="0.05" length="0.06"/></geometry></collision>
  </link>
  <link name="panda_link7">
    <inertial><origin xyz="0 0 0.08"/><mass value="0.5"/><inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/></inertial>
    <collision><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.045" length="0.08"/></geometry></collision>
  </link>
  <link name="panda_link8"/>
  <link name="panda_hand">
    <inertial><origin xyz="0 0 0.03"/><mass value="0.73"/><inertia ixx="0.002" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.002"/></inertial>
    <collision><origin xyz="0 0 0.03"/><geometry><box size="0.05 0.2 0.05"/></geometry></collision>
  </link>
  <link name="panda_leftfinger">
    <inertial><origin xyz="0 0.01 0.027"/><mass value="0.015"/><inertia ixx="2.4e-6" ixy="0" ixz="0" iyy="2.4e-6" iyz="0" izz="1e-6"/></inertial>
    <collision><origin xyz="0 0.01 0.027"/><geometry><box size="0.02 0.02 0.054"/></geometry></collision>
  </link>
  <link name="panda_rightfinger">
    <inertial><origin xyz="0 -0.01 0.027"/><mass value="0.015"/><inertia ixx="2.4e-6" ixy="0" ixz="0" iyy="2.4e-6" iyz="0" izz="1e-6"/></inertial>
    <collision><origin xyz="0 -0.01 0.027"/><geometry><box size="0.02 0.02 0.054"/></geometry></collision>
  </link>

  <joint name="panda_joint1" type="revolute">
    <origin xyz="0 0 0.333" rpy="0 0 0"/><parent link="panda_link0"/><child link="panda_link1"/>
    <axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.1750"/>
  </joint>
  <joint name="panda_joint2" type="revolute">
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/><parent link="panda_link1"/><child link="panda_link2"/>
    <axis xyz="0 0 1"/><limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.1750"/>
  </joint>
  <joint name="panda_joint3" type="revolute">
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/><parent link="panda_link2"/><child link="panda_link3"/>
    <axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.1750"/>
  </joint>
  <joint name="panda_joint4" type="revolute">
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/><parent link="panda_link3"/><child link="panda_link4"/>
    <axis xyz="0 0 1"/><limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.1750"/>
  </joint>
  <joint name="panda_joint5" type="revolute">
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/><parent link="panda_link4"/><child link="panda_link5"/>
    <axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.6100"/>
  </joint>
  <joint name="panda_joint6" type="revolute">
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><parent link="panda_link5"/><child link="panda_link6"/>
    <axis xyz="0 0 1"/><limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.6100"/>
  </joint>
  <joint name="panda_joint7" type="revolute">
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/><parent link="panda_link6"/><child link="panda_link7"/>
    <axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.6100"/>
  </joint>
  <joint name="panda_joint8" type="fixed">
    <origin xyz="0 0 0.107" rpy="0 0 0"/><parent link="panda_link7"/><child link="panda_link8"/>
  </joint>
  <joint name="panda_hand_joint" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 -0.7853981633974483"/><parent link="panda_link8"/><child link="panda_hand"/>
  </joint>
  <joint name="panda_finger_joint1" type="prismatic">
    <origin xyz="0 0 0.0584" rpy="0 0 0"/><parent link="panda_hand"/><child link="panda_leftfinger"/>
    <axis xyz="0 1 0"/><limit lower="0.0" upper="0.04" effort="100" velocity="0.2"/>
  </joint>
  <joint name="panda_finger_joint2" type="prismatic">
    <origin xyz="0 0 0.0584" rpy="0 0 0"/><parent link="panda_hand"/><child link="panda_rightfinger"/>
    <axis xyz="0 -1 0"/><limit lower="0.0" upper="0.04" effort="100" velocity="0.2"/>
  </joint>
</robot>
