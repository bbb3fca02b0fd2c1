"""Readers and writers: glTF, BVH, images, video, shot files."""
