"""The shared bottom of bimloc: errors, SE(2) poses, TUM trajectories, bags and the laser's
mount, and the typed configuration loader. It imports no other bimloc layer."""
