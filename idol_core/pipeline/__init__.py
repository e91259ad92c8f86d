"""End-to-end jobs: photo -> avatar files (reconstruct), avatar + motion -> frames (animate)."""
