"""Helpers of :mod:`pipeline.simulate`: rotation matrices, smooth profiles and the exercise motions."""
