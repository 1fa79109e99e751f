"""Generated test data with exact ground truth: synthetic ruins (ruins), hostile scanned sites
(sites), exact meshes (meshes) and the demo. Used by the tests, the benchmarks and the CLI's
sample/demo from a checkout; not part of the Blender extension."""
