"""DDPG agent: networks, normalizer, the update and an inference-only policy."""
