"""Reading and writing: manifests, traces, tables."""
