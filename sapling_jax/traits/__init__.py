"""Traits of one sapling cloud (any source: NeRF export, TLS, synthetic truth, real trees).

``measure.measure_traits(cloud, cfg) -> Traits``: height (``height``), Laplacian-contraction skeleton
(``skeleton``), rooted topology tree (``topology``), bifurcations (``bifurcations``), leaf/wood split
and LWR (``segmentation``; the default rule's per-point ``features`` and wood ``classifier``), vertical
leaf profile (``profile``); ``change`` compares two sessions of a
sapling, ``compare`` a cloud with a reference (TLS). Never imports ``nerf``.
"""
