"""Training pipeline: data generation, action space, GeoFormer and policy training, evaluation, metrics."""
