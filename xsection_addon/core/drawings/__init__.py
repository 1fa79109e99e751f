"""A section as a drawing: vector outlines, SVG, DXF, sheets, the backdrop, contact sheets."""
