"""The paper's localization chain (Sec. III-B to III-D), one module a step, in the order a frame meets them.

* :mod:`~magsuture.localize.paper.preprocess`: crop, circle mask, resize, normalise; network <-> frame pixels.
* :mod:`~magsuture.localize.paper.debias`: the bias map of persistent false positives.
* :mod:`~magsuture.localize.paper.clusters`: DBSCAN of mask pixels, clusters below ``N_min`` dropped.
* :mod:`~magsuture.localize.paper.ransac`: a vectorised RANSAC line fit.
* :mod:`~magsuture.localize.paper.needle_points`: Algorithm 1 and the visible ends.
* :mod:`~magsuture.localize.paper.correction`: heading from the class bits, centre from the visible end.
* :mod:`~magsuture.localize.paper.tracking`: flip correction and a Kalman filter over frames (named by
  the paper, built here).
"""
