# The learner that sees terrain (issue 24): two choices that are not the paper's, measured in
# docs/design.md ("What the score knows"). On the synthetic world's held-out drives (two
# seeds, 8 epochs) they raise the within-row AUROC from 0.733 / 0.696 / 0.814 to
# 0.836 / 0.821 / 0.842 on unpaved / snowy / night. Not the default: with CamVid's corridor
# labels (image-only, so no segments) the ranking took AUROC from 0.975 to 0.701.
model:
  row_rank_weight: 1.0    # within-row PU ranking: positives above the unlabeled cells of their row
labeling:
  segments:
    enabled: true         # wheel strips grown to the colour segments they mostly cover (LiDAR-checked)
