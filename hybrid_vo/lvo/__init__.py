"""L-VO: 3D flow association, dual-stream network, bivariate Gaussian loss."""
