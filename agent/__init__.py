"""The paper's DQN (the only package that imports torch), its policies, the Gymnasium training
env over the mock simulator, training and evaluation."""
