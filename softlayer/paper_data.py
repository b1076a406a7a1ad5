"""Data from the paper: Table I, "Forces verses maximum deformation at the center of contact area".

Source: A. K. Narwal, K. D. Gupta, "Evaluation of Dynamics of Soft Contact Rolling using Multibond Graph
Approach", Sec. III, Case 1 (the disc placed at the centre of a 0.25 m x 5 mm silicone-rubber layer).
The deformations are printed to 0.01 mm.
"""
import numpy as np

__all__ = ["TABLE1_FORCE_N", "TABLE1_DEFORMATION_MM", "FIG7_TIMES_S"]

TABLE1_FORCE_N = np.array([0.0, 9.81, 19.62, 29.43, 39.24, 49.05, 58.86, 68.67, 78.48, 88.29, 98.10])
TABLE1_DEFORMATION_MM = np.array([0.0, 0.13, 0.20, 0.28, 0.33, 0.39, 0.42, 0.49, 0.53, 0.57, 0.61])

# Snapshot times of Fig. 7 (a)-(i) that survived in the text; (b) is lost.
FIG7_TIMES_S = (0.0, 0.3652, 0.4441, 0.5017, 0.5665, 0.6451, 0.7473, 1.9538)
