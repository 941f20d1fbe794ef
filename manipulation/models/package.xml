<?xml version="1.0"?>
<!--
  The robot and scene models of the course, authored in this repository from
  published numbers (see manipulation/models/__init__.py).  Registering this
  file with a Drake PackageMap makes every model loadable as
  package://manipulation/<subdir>/<file>, e.g.
  package://manipulation/iiwa/iiwa7.sdf.  Nothing here is downloaded.
-->
<package format="2">
  <name>manipulation</name>
  <version>0.1.0</version>
  <description>
    Offline models for the manipulation course: a 7-joint KUKA LBR iiwa 7 R800,
    a Schunk WSG-50 gripper, the 6.881 station's table, cabinet and bins, and
    six YCB objects with generated textures.
  </description>
  <maintainer email="course-staff@example.com">Course staff</maintainer>
  <license>BSD-3-Clause</license>
</package>
