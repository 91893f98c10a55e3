<?xml version="1.0"?>
<!--
  ANYmal D for wary: one link per moving joint (13 links, 12 revolute joints, 4 foot frames at the foot-sphere centres).

  Numbers (masses, centres of mass, inertias, joint origins, limits) are the published ANYmal D
  dimensions as given by the ANYbotics description (anymal_d_simple_description, BSD-3-Clause), with
  every fixed joint collapsed into its parent (mass, centre of mass and inertia composed; see
  wary_sim::urdf) and the inspection payload (mount, pan, tilt: 5.49 kg) removed: total 51.54 kg.
  Link frames are parallel to the base at q = 0, so offsets read in base axes: thigh 0.285 m.
  Collisions are primitives only and a reduced set: base box; per thigh its box and the knee-end
  cylinder; per shank the shank tube (shortened by 6 cm at its lower end so that it does not
  touch flat ground in stance) and the foot sphere (r 0.031455 m). Regenerate the body with
  the ignored test write_collapsed_anymal_d in crates/sim/tests/fixtures.rs.
-->
<robot name="anymal_d">
  <link name="base">
    <inertial>
      <origin xyz="-0.016448109 0.000682107 -0.011954169" rpy="0 0 0"/>
      <mass value="26.36305"/>
      <inertia ixx="0.251773457" ixy="0.005083769" ixz="0.023868154" iyy="1.467867288" iyz="0.000582816" izz="1.533961025"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.016" rpy="0 0 0"/>
      <geometry><box size="0.894 0.1615 0.256"/></geometry>
    </collision>
  </link>
  <link name="LF_HIP">
    <inertial>
      <origin xyz="0.035046993 -0.001226767 0" rpy="0 0 0"/>
      <mass value="0.36586"/>
      <inertia ixx="0.000238523" ixy="0.000003255" ixz="0.000000013" iyy="0.000558246" iyz="0.000000018" izz="0.000443321"/>
    </inertial>
  </link>
  <link name="LF_THIGH">
    <inertial>
      <origin xyz="-0.000087955 0.090511296 -0.140188024" rpy="0 0 0"/>
      <mass value="5.1322"/>
      <inertia ixx="0.107958781" ixy="0.00014199" ixz="0.000403" iyy="0.104880226" iyz="0.02005945" izz="0.013932881"/>
    </inertial>
    <collision>
      <origin xyz="0 0.09513 -0.1425" rpy="0 0 0"/>
      <geometry><box size="0.093 0.063 0.285"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0.085065 -0.285" rpy="1.570796327 0 0"/>
      <geometry><cylinder radius="0.07" length="0.08313"/></geometry>
    </collision>
  </link>
  <link name="LF_SHANK">
    <inertial>
      <origin xyz="0.050933547 0.008085911 -0.090019345" rpy="0 0 0"/>
      <mass value="0.79598"/>
      <inertia ixx="0.016664971" ixy="0.000054325" ixz="0.003549035" iyy="0.018910892" iyz="0.000062296" izz="0.002531208"/>
    </inertial>
    <collision>
      <origin xyz="0.1 0.005358847 -0.134216803" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0175" length="0.33572"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.1 0.014108847 -0.362076803" rpy="0 0 0"/>
      <geometry><sphere radius="0.031455"/></geometry>
    </collision>
  </link>
  <link name="RF_HIP">
    <inertial>
      <origin xyz="0.035046993 0.001226767 0" rpy="0 0 0"/>
      <mass value="0.36586"/>
      <inertia ixx="0.000238523" ixy="-0.000003255" ixz="0.000000013" iyy="0.000558246" iyz="-0.000000018" izz="0.000443321"/>
    </inertial>
  </link>
  <link name="RF_THIGH">
    <inertial>
      <origin xyz="-0.000087955 -0.090511296 -0.140188024" rpy="0 0 0"/>
      <mass value="5.1322"/>
      <inertia ixx="0.107958781" ixy="-0.000281268" ixz="0.000242195" iyy="0.104880226" iyz="-0.02005945" izz="0.013932881"/>
    </inertial>
    <collision>
      <origin xyz="0 -0.09513 -0.1425" rpy="0 0 0"/>
      <geometry><box size="0.093 0.063 0.285"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 -0.085065 -0.285" rpy="1.570796327 0 0"/>
      <geometry><cylinder radius="0.07" length="0.08313"/></geometry>
    </collision>
  </link>
  <link name="RF_SHANK">
    <inertial>
      <origin xyz="0.050933547 -0.008085911 -0.090019345" rpy="0 0 0"/>
      <mass value="0.79598"/>
      <inertia ixx="0.016664971" ixy="-0.000054325" ixz="0.003549035" iyy="0.018910892" iyz="-0.000062296" izz="0.002531208"/>
    </inertial>
    <collision>
      <origin xyz="0.1 -0.005358847 -0.134216803" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0175" length="0.33572"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.1 -0.014108847 -0.362076803" rpy="0 0 0"/>
      <geometry><sphere radius="0.031455"/></geometry>
    </collision>
  </link>
  <link name="LH_HIP">
    <inertial>
      <origin xyz="-0.035046993 -0.001226767 0" rpy="0 0 0"/>
      <mass value="0.36586"/>
      <inertia ixx="0.000238523" ixy="-0.000003255" ixz="-0.000000013" iyy="0.000558246" iyz="0.000000018" izz="0.000443321"/>
    </inertial>
  </link>
  <link name="LH_THIGH">
    <inertial>
      <origin xyz="0.000087955 0.090511296 -0.140188024" rpy="0 0 0"/>
      <mass value="5.1322"/>
      <inertia ixx="0.107958781" ixy="-0.000281268" ixz="-0.000242195" iyy="0.104880226" iyz="0.02005945" izz="0.013932881"/>
    </inertial>
    <collision>
      <origin xyz="0 0.09513 -0.1425" rpy="0 0 0"/>
      <geometry><box size="0.093 0.063 0.285"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0.085065 -0.285" rpy="1.570796327 0 0"/>
      <geometry><cylinder radius="0.07" length="0.08313"/></geometry>
    </collision>
  </link>
  <link name="LH_SHANK">
    <inertial>
      <origin xyz="-0.050933547 0.008085911 -0.090019345" rpy="0 0 0"/>
      <mass value="0.79598"/>
      <inertia ixx="0.016664971" ixy="-0.000054325" ixz="-0.003549035" iyy="0.018910892" iyz="0.000062296" izz="0.002531208"/>
    </inertial>
    <collision>
      <origin xyz="-0.1 0.005358847 -0.134216803" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0175" length="0.33572"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.1 0.014108847 -0.362076803" rpy="0 0 0"/>
      <geometry><sphere radius="0.031455"/></geometry>
    </collision>
  </link>
  <link name="RH_HIP">
    <inertial>
      <origin xyz="-0.035046993 0.001226767 0" rpy="0 0 0"/>
      <mass value="0.36586"/>
      <inertia ixx="0.000238523" ixy="0.000003255" ixz="-0.000000013" iyy="0.000558246" iyz="-0.000000018" izz="0.000443321"/>
    </inertial>
  </link>
  <link name="RH_THIGH">
    <inertial>
      <origin xyz="0.000087955 -0.090511296 -0.140188024" rpy="0 0 0"/>
      <mass value="5.1322"/>
      <inertia ixx="0.107958781" ixy="0.00014199" ixz="-0.000403" iyy="0.104880226" iyz="-0.02005945" izz="0.013932881"/>
    </inertial>
    <collision>
      <origin xyz="0 -0.09513 -0.1425" rpy="0 0 0"/>
      <geometry><box size="0.093 0.063 0.285"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 -0.085065 -0.285" rpy="1.570796327 0 0"/>
      <geometry><cylinder radius="0.07" length="0.08313"/></geometry>
    </collision>
  </link>
  <link name="RH_SHANK">
    <inertial>
      <origin xyz="-0.050933547 -0.008085911 -0.090019345" rpy="0 0 0"/>
      <mass value="0.79598"/>
      <inertia ixx="0.016664971" ixy="0.000054325" ixz="-0.003549035" iyy="0.018910892" iyz="-0.000062296" izz="0.002531208"/>
    </inertial>
    <collision>
      <origin xyz="-0.1 -0.005358847 -0.134216803" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0175" length="0.33572"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.1 -0.014108847 -0.362076803" rpy="0 0 0"/>
      <geometry><sphere radius="0.031455"/></geometry>
    </collision>
  </link>
  <joint name="LF_HAA" type="revolute">
    <parent link="base"/>
    <child link="LF_HIP"/>
    <origin xyz="0.304 0.109 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.7853985" upper="0.6108655" effort="80" velocity="8.5"/>
  </joint>
  <joint name="LF_HFE" type="revolute">
    <parent link="LF_HIP"/>
    <child link="LF_THIGH"/>
    <origin xyz="0.069 0.006 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-9.424777961" upper="9.424777961" effort="80" velocity="8.5"/>
  </joint>
  <joint name="LF_KFE" type="revolute">
    <parent link="LF_THIGH"/>
    <child link="LF_SHANK"/>
    <origin xyz="0 0.1805 -0.285" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-9.424777961" upper="9.424777961" effort="80" velocity="8.5"/>
  </joint>
  <joint name="RF_HAA" type="revolute">
    <parent link="base"/>
    <child link="RF_HIP"/>
    <origin xyz="0.304 -0.109 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.6108655" upper="0.7853985" effort="80" velocity="8.5"/>
  </joint>
  <joint name="RF_HFE" type="revolute">
    <parent link="RF_HIP"/>
    <child link="RF_THIGH"/>
    <origin xyz="0.069 -0.006 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-9.424777961" upper="9.424777961" effort="80" velocity="8.5"/>
  </joint>
  <joint name="RF_KFE" type="revolute">
    <parent link="RF_THIGH"/>
    <child link="RF_SHANK"/>
    <origin xyz="0 -0.1805 -0.285" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-9.424777961" upper="9.424777961" effort="80" velocity="8.5"/>
  </joint>
  <joint name="LH_HAA" type="revolute">
    <parent link="base"/>
    <child link="LH_HIP"/>
    <origin xyz="-0.304 0.109 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.7853985" upper="0.6108655" effort="80" velocity="8.5"/>
  </joint>
  <joint name="LH_HFE" type="revolute">
    <parent link="LH_HIP"/>
    <child link="LH_THIGH"/>
    <origin xyz="-0.069 0.006 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-9.424777961" upper="9.424777961" effort="80" velocity="8.5"/>
  </joint>
  <joint name="LH_KFE" type="revolute">
    <parent link="LH_THIGH"/>
    <child link="LH_SHANK"/>
    <origin xyz="0 0.1805 -0.285" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-9.424777961" upper="9.424777961" effort="80" velocity="8.5"/>
  </joint>
  <joint name="RH_HAA" type="revolute">
    <parent link="base"/>
    <child link="RH_HIP"/>
    <origin xyz="-0.304 -0.109 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.6108655" upper="0.7853985" effort="80" velocity="8.5"/>
  </joint>
  <joint name="RH_HFE" type="revolute">
    <parent link="RH_HIP"/>
    <child link="RH_THIGH"/>
    <origin xyz="-0.069 -0.006 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-9.424777961" upper="9.424777961" effort="80" velocity="8.5"/>
  </joint>
  <joint name="RH_KFE" type="revolute">
    <parent link="RH_THIGH"/>
    <child link="RH_SHANK"/>
    <origin xyz="0 -0.1805 -0.285" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-9.424777961" upper="9.424777961" effort="80" velocity="8.5"/>
  </joint>
  <link name="LF_FOOT"/>
  <joint name="LF_SHANK_LF_FOOT" type="fixed">
    <parent link="LF_SHANK"/>
    <child link="LF_FOOT"/>
    <origin xyz="0.1 0.014108847 -0.362076803" rpy="0 0 0"/>
  </joint>
  <link name="RF_FOOT"/>
  <joint name="RF_SHANK_RF_FOOT" type="fixed">
    <parent link="RF_SHANK"/>
    <child link="RF_FOOT"/>
    <origin xyz="0.1 -0.014108847 -0.362076803" rpy="0 0 0"/>
  </joint>
  <link name="LH_FOOT"/>
  <joint name="LH_SHANK_LH_FOOT" type="fixed">
    <parent link="LH_SHANK"/>
    <child link="LH_FOOT"/>
    <origin xyz="-0.1 0.014108847 -0.362076803" rpy="0 0 0"/>
  </joint>
  <link name="RH_FOOT"/>
  <joint name="RH_SHANK_RH_FOOT" type="fixed">
    <parent link="RH_SHANK"/>
    <child link="RH_FOOT"/>
    <origin xyz="-0.1 -0.014108847 -0.362076803" rpy="0 0 0"/>
  </joint>
</robot>
