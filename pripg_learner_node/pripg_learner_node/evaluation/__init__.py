"""The paper's evaluation metrics, the plots and the rollout videos."""
