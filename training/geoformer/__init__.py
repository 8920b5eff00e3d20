"""GeoFormer (paper Sec. III-A, Appendix A "GeoFormer Training"): a cascade of homography predictors that warps the
robot view onto the ego view, trained adversarially against a Wasserstein critic; its inverse aligns ego frames
to the robot view.

Modules: ``config`` (frozen dataclass + registry), ``sl3`` (paper eq. (1), eqs. (9)-(10): p -> P -> exp),
``warp`` (kornia warp eq. (2), support mask and composite eqs. (4)/(13), inverse alignment eqs. (5)/(14)),
``model`` (the nn.Modules: predictors, cascade eq. (3), fused inference), ``critic``, ``losses`` (eqs. (15)-(17)),
``checkpoint`` (safetensors files), ``aligner`` (inference on images), ``data`` (task pools, synthetic and MuJoCo
sources), ``train``, ``baselines`` and ``evaluate``. Equation -> function -> test: docs/equations.md.
Nothing here imports a transport (no fastapi, no zenoh); only ``data`` imports MuJoCo.
"""
