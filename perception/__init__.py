"""Depth sources, point clouds, the rolling voxel map, frames and transforms."""
