"""Policy training: the 3-stage pipeline's stages (``train_stage``), their configs, the batch composition, the
schedule, resume state and DDP (paper Alg. 1, Sec. III-C, Appendix "Policy Training Hyperparameters")."""
