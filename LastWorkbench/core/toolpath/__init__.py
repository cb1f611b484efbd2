"""Rotary last-milling CAM: cutter locations, strategies, posts, stock simulation.

Pure numpy/scipy (no FreeCAD).  Input is a triangle mesh of the last in mm in the
canonical frame (Z heel to toe, +Y up); the rotary (A) axis is parallel to Z.
See droptool.py for the machine model and angle convention.
"""
