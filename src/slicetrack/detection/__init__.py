"""Proposals (cascade, paper 5.2.2), the MDP tracker (5.1-5.5, 6), 3D recovery and the pipeline.

Filled by the detector and tracker issues.
"""
