<?xml version="1.0"?>
<package format="2">
  <name>drake_rodservo</name>
  <version>0.1.0</version>
  <description>Models of the drake_rodservo scene: UR5, table, rod clamp, scenarios.</description>
  <maintainer email="rodservo@example.com">drake_rodservo developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
