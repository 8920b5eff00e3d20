"""GeoFormer (paper Sec. III-A, Appendix "GeoFormer Training"): a cascade of homography predictors that warps the
robot view onto the ego view, trained adversarially against a Wasserstein critic; its inverse aligns ego frames
to the robot view.

Modules: ``config`` (frozen dataclass + registry), ``sl3`` (eq. 1 / 9-10: p -> P -> exp), ``model`` (predictors,
cascade), ``warp`` (kornia warp, support mask, composite eq. 4, inverse align eq. 15), ``critic``, ``losses``,
``train``, ``checkpoint``, ``baselines`` and ``evaluate``. Nothing here imports a transport (no fastapi, no zenoh).
"""
