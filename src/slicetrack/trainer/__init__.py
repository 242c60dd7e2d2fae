"""Fits the cascade, the Positive SVM and the Offline SVM (5.4.4) and writes model files (no pickle)."""
