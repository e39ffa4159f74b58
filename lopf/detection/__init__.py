"""Person detection (paper §III-A): ground and outlier removal, clustering, cluster features, the CNN."""
