"""Looking at runs: stick-figure animations of run folders (GIF, MP4, HTML)."""
