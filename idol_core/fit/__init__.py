"""Single-image SMPL-X estimation: person mask + keypoints (mediapipe, bundled models),
SMPLify-style optimisation of shape, pose, hands and camera, IDOL's input framing."""
