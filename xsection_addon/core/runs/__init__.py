"""Many sections: parallel series from one pass, batches of planes and tiles."""
