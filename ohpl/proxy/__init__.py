"""The image task and its learner: the one hand-eye image, the RoI task and its reward, the
localisation env, augmentation, the Q-network with its dynamic filter (and the C kernel), DQN,
evaluation, corruptions, pictures of episodes and the exported policy."""
