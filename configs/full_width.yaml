# The CPU preset before the half-width trunk: ResNet-18 at full width (the torchvision
# layout, so `model.weights` can start it from a torchvision file). It scores a frame in
# about twice the time of the default and keeps up with 10 Hz less often on 2 cores; unpaved
# seed 1 after 30 epochs: AUROC 0.857 against the default's 0.844 and 0.849 (two seeds).
model:
  width: 1.0
