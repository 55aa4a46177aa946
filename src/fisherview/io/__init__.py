"""File formats: everything that touches the disk lives here, not in the math core."""
