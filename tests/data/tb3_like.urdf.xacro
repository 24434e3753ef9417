<?xml version="1.0"?>
<!-- A TurtleBot3-Burger-like differential drive for tests/test_import_urdf.py: two continuous
     wheel joints (the right one mounted flipped, so its positive rotation drives backward),
     two rear ball casters, xacro properties, an argument and an include through $(find). -->
<robot name="tb3_like" xmlns:xacro="http://ros.org/wiki/xacro">
  <xacro:arg name="base_mass" default="0.8255"/>
  <xacro:include filename="$(find tb3_like_description)/urdf/common.xacro"/>
  <xacro:property name="base_z" value="0.010"/>
  <xacro:property name="axle_z" value="0.023"/>
  <xacro:property name="caster_x" value="-0.081"/>
  <xacro:property name="caster_y" value="0.050"/>

  <link name="base_footprint"/>
  <joint name="base_joint" type="fixed">
    <parent link="base_footprint"/>
    <child link="base_link"/>
    <origin xyz="0 0 ${base_z}" rpy="0 0 0"/>
  </joint>

  <link name="base_link">
    <collision>
      <origin xyz="-0.032 0 0.070" rpy="0 0 0"/>
      <geometry><box size="0.140 0.140 0.143"/></geometry>
    </collision>
    <inertial>
      <origin xyz="-0.032 0 0.070" rpy="0 0 0"/>
      <mass value="$(arg base_mass)"/>
      <inertia ixx="0.0022" ixy="0" ixz="0" iyy="0.0022" iyz="0" izz="0.0020"/>
    </inertial>
  </link>

  <xacro:macro name="wheel" params="side y roll">
    <joint name="wheel_${side}_joint" type="continuous">
      <parent link="base_link"/>
      <child link="wheel_${side}_link"/>
      <origin xyz="0 ${y} ${axle_z}" rpy="${roll} 0 0"/>
      <axis xyz="0 0 1"/>
    </joint>
    <link name="wheel_${side}_link">
      <collision>
        <origin xyz="0 0 0" rpy="0 0 0"/>
        <geometry><cylinder length="${wheel_width}" radius="${wheel_radius}"/></geometry>
      </collision>
      <inertial>
        <origin xyz="0 0 0"/>
        <mass value="${wheel_mass}"/>
        <inertia ixx="${wheel_mass * (3 * wheel_radius**2 + wheel_width**2) / 12}" ixy="0"
                 ixz="0" iyy="${wheel_mass * (3 * wheel_radius**2 + wheel_width**2) / 12}"
                 iyz="0" izz="${wheel_mass * wheel_radius**2 / 2}"/>
      </inertial>
    </link>
  </xacro:macro>
  <xacro:wheel side="left" y="${wheel_y}" roll="${-pi / 2}"/>
  <xacro:wheel side="right" y="${-wheel_y}" roll="${pi / 2}"/>

  <xacro:macro name="caster" params="side y">
    <joint name="caster_${side}_joint" type="fixed">
      <parent link="base_link"/>
      <child link="caster_${side}_link"/>
      <origin xyz="${caster_x} ${y} ${caster_radius - base_z}" rpy="0 0 0"/>
    </joint>
    <link name="caster_${side}_link">
      <collision>
        <origin xyz="0 0 0" rpy="0 0 0"/>
        <geometry><sphere radius="${caster_radius}"/></geometry>
      </collision>
      <inertial>
        <origin xyz="0 0 0"/>
        <mass value="${caster_mass}"/>
        <inertia ixx="${0.4 * caster_mass * caster_radius**2}" ixy="0" ixz="0"
                 iyy="${0.4 * caster_mass * caster_radius**2}" iyz="0"
                 izz="${0.4 * caster_mass * caster_radius**2}"/>
      </inertial>
    </link>
  </xacro:macro>
  <xacro:caster side="left" y="${caster_y}"/>
  <xacro:caster side="right" y="${-caster_y}"/>
</robot>
