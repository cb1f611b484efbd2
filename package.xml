<?xml version="1.0" encoding="UTF-8" standalone="no" ?>
<package format="1" xmlns="https://wiki.freecad.org/Package_Metadata">
  <name>LastWorkbench</name>
  <description>Foot scan to custom shoe last: scan, segment, fit NURBS cross-sections, customize a standard last (Shi et al. 2009), loft, STEP and rotary milling toolpaths.</description>
  <version>0.1.0</version>
  <date>2026-12-13</date>
  <maintainer email="lastworkbench@users.noreply.invalid">LastWorkbench developers</maintainer>
  <license file="LICENSE">LGPL-2.1-or-later</license>
  <url type="repository" branch="main">https://example.invalid/LastWorkbench</url>
  <icon>icons/LastWorkbench.svg</icon>
  <depend>numpy</depend>
  <depend>scipy</depend>
  <depend>opencv-python</depend>
  <depend>pyserial</depend>
  <content>
    <workbench>
      <name>LastWorkbench</name>
      <classname>LastWorkbench</classname>
      <subdirectory>./</subdirectory>
      <icon>icons/LastWorkbench.svg</icon>
      <freecadmin>0.20.0</freecadmin>
      <pythonmin>3.8</pythonmin>
      <tag>footwear</tag>
      <tag>shoe last</tag>
      <tag>NURBS</tag>
      <tag>CAM</tag>
    </workbench>
  </content>
</package>
