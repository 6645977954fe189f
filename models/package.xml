<?xml version="1.0"?>
<package format="2">
  <name>drake_fdi</name>
  <version>0.1.0</version>
  <description>Robot models shipped with drake_fdi.</description>
  <maintainer email="drake-fdi@example.invalid">drake_fdi</maintainer>
  <license>BSD-3-Clause</license>
</package>
