"""Rig data model: skeleton, clip, character, forward kinematics and skinning."""
