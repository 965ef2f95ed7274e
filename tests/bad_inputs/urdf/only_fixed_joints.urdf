<?xml version="1.0"?>
<robot name="arm">
  <link name="base"/>
  <link name="tool"/>
  <joint name="tool_joint" type="fixed">
    <parent link="base"/>
    <child link="tool"/>
    <origin xyz="0 0 0.1"/>
    <axis xyz="0 1 0"/>
  </joint>
</robot>
