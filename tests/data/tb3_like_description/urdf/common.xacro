<?xml version="1.0"?>
<!-- properties shared by tb3_like.urdf.xacro, included through $(find tb3_like_description) -->
<robot xmlns:xacro="http://ros.org/wiki/xacro">
  <xacro:property name="wheel_radius" value="0.033"/>
  <xacro:property name="wheel_width" value="0.018"/>
  <xacro:property name="wheel_mass" value="0.0285"/>
  <xacro:property name="wheel_y" value="0.080"/>
  <xacro:property name="caster_radius" value="0.006"/>
  <xacro:property name="caster_mass" value="0.005"/>
</robot>
