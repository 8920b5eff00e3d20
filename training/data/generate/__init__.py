"""Sim data for the paper's four sources (Alg. 1): HB broad ego, HT task ego, G glove, R robot.

``python -m training.data.generate --source HT --task pick_place --episodes N --out STORE [--shard I/K]``; the
pieces: ``hb`` / ``ht`` (human recordings by the avatar), ``sources`` (one job -> episodes), ``convert`` (through
the teleop retargeting library), ``shards`` / ``ray_engine`` (sharded, resumable generation).
"""
