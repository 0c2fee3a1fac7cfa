# The paper's settings (Seo, Sim and Shim, RA-L 2023), for a GPU: ResNet-50 PSPNet, 256 x 256
# crops, batch 64, 60 epochs, Adam lr 1e-3 with polynomial decay. Everything not listed keeps
# the default, which already holds the paper's value where it gives one (d = 128, 8 coupling
# blocks, K = 256 prototypes, 3 Sinkhorn iterations, NT-Xent temperature 0.1).
model:
  backbone: resnet50
  width: 1.0              # the full ResNet-50
  output_stride: 8        # PSPNet's dilated ResNet
  image_height: 384       # not stated in the paper; large enough for 256 crops
  readout: centre         # the paper scores with its centre C_p (the default reads out a bank)
  row_rank_weight: 0.0    # the paper's objective alone (the default adds the within-row ranking)
  local_weight: 0.0       # no local appearance branch (the default scores with it)
labeling:
  segments:
    enabled: false        # the paper's wheel strips (the default grows them to segments)
augment:
  crop_size: 256
train:
  epochs: 60
  batch_size: 64
  lr: 1.0e-3
  poly_power: 0.9         # "polynomial decay"; 0.9 is PSPNet's power
  max_minutes: null
  workers: 4
