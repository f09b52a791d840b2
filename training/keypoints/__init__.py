"""Keypoints to hand: the default mesh regressor on the real-photo front end's outputs.

MediaPipe's landmark network gives 21 2D keypoints and 21 metric "world" landmarks; this
package maps them to our hand layer's pose, shape and a crop camera (`model`), trains on
kinematic samples of the pose/shape prior with a noise model measured from that network
(`data`, `noise`, `measure`), and evaluates the result (`evaluate`).
"""
