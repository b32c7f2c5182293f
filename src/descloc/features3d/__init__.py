"""3D keypoints and descriptors on the dense map: ports of PCL's 3D SIFT, Harris 3D, intensity
gradient and RIFT.
"""
