"""One section: plane, slab query, raster, the stages (morphology, bridges, fill, post), auto,
the parameters and the one orchestration (pipeline.section)."""
