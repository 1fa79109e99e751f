"""Files in and out: point readers, the spatial index, the section folder, atomic writing,
PNG encoding and GIS world files."""
