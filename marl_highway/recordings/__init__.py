"""Recorded traffic: levelX recordings (highD) read into the world's frame (``levelx``)."""

from marl_highway.recordings.levelx import Recording, RecordingError, read_recording

__all__ = ["Recording", "RecordingError", "read_recording"]
