"""The section engine: pure NumPy + OpenCV, never imports bpy."""
