"""Scene geometry: lidar to image projection (:mod:`.projection`), disparity <-> depth (:mod:`.disparity`), and
the lower and upper scene of a frame, below and above its lidar's reach (:mod:`.regions`, torch and numpy)."""
