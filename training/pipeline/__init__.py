"""The whole training pipeline of paper Alg. 1 (``run_pipeline``) and its co-training ablation (``run_ablation``)."""
