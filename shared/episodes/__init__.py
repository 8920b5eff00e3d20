"""Episode storage: one writer and one reader used by every recorder and generator.

On disk (open formats: JSON, Parquet, JPEG/PNG)::

    <root>/dataset.json                      format, version, fps, action names
    <root>/episodes/episode_000000/meta.json episode metadata (task, seed, source tag, instruction, result, ...)
    <root>/episodes/episode_000000/steps.parquet
        step:int32  stamp_ns:int64  q:list<float32>[24]  [dq:list<float32>[24]]  action:list<float32>[24]
        intervention:bool  instruction:string  frame files per camera
    <root>/episodes/episode_000000/frames/<camera>/000000.jpg
    <root>/episodes/.partial-<uuid>/         an episode being written (never read as an episode)

An episode is written inside its own ``.partial-*`` folder and becomes visible only by one atomic rename once
everything is on disk and fsynced, so a writer killed at any moment leaves every earlier episode intact.
"""

from shared.episodes.format import SOURCES, EpisodeFormatError
from shared.episodes.reader import Episode
from shared.episodes.store import EpisodeStore
from shared.episodes.writer import EpisodeWriter

__all__ = ["SOURCES", "Episode", "EpisodeFormatError", "EpisodeStore", "EpisodeWriter"]
