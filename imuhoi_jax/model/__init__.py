"""The model: IMU inputs, the three stages (contact / velocity, poser + root, object fusion),
the physics cues, the body model, the losses, and the model-family interface with the baselines.
"""
