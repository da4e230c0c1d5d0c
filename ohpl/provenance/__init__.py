"""What every stage output carries and how it is written: manifests (parameters, commit, versions,
renderer), code digests that key caches, atomic writes, bounded reads, and run-folder locks."""
