"""Training lopf's person classifier: cluster datasets, augmentation, training, evaluation, ablations, the
SVM baseline. Imports lopf; lopf never imports this."""
