# The paper's published figures, each table under its label in the paper's TeX
# (shared/reference/paper.tex beside the repository; tests/pipelines/test_paper.py checks every
# number here against it). Chamfer distance x 100; a cell [CD, CD after ICP] has null where the
# paper gives no figure. Read by pipelines.comparison.paper_numbers.

# "CD on single-category task", ShapeNet chairs: {method: CD}.
tab:one-category:
  "3D CNN (vol. loss only)": 4.49
  "PTN (proj. loss only)": 4.35
  "PTN (vol. & proj. loss)": 4.43
  "Tatarchenko et al.": 5.40
  "Lin et al.": 3.53
  "Ours-S_dt": 3.68
  "Ours-S_d+t": 3.04

# Each table's `mean` says which mean its mean rows are (recon.evaluation.means: models,
# categories or images; tests/pipelines/test_paper_means.py recomputes every mean row from the
# table's other rows by it); `mean_by_method`: a column whose mean is of another kind.

# "Average CD of multiple-seen-category experiments on ShapeNet": a cell per method of each row.
# The mean is over test models (the 3D-R2N2 test split's counts per category) but for 3D-R2N2's
# and PSGN's columns (3D-LMNet's paper's figures), which are means over categories.
tab:shapenet-seen:
  mean: models
  mean_by_method: {"3D-R2N2": categories, "PSGN": categories}
  methods: ["3D-R2N2", "PSGN", "3D-LMNet", "Ours-S_dt", "Ours-S_d+t"]
  rows:
    airplane: [[null, 4.79], [null, 2.79], [6.16, 2.26], [3.70, 3.37], [4.19, 3.66]]
    bench: [[null, 4.93], [null, 3.80], [5.79, 3.72], [4.27, 3.83], [3.40, 3.10]]
    cabinet: [[null, 4.04], [null, 4.91], [6.98, 4.46], [6.77, 5.89], [4.88, 4.50]]
    car: [[null, 4.81], [null, 3.85], [3.17, 2.91], [2.93, 2.95], [2.90, 2.90]]
    chair: [[null, 4.93], [null, 4.24], [7.08, 3.74], [4.47, 4.12], [3.59, 3.22]]
    display: [[null, 5.04], [null, 4.25], [7.89, 3.72], [5.55, 4.94], [4.71, 3.85]]
    lamp: [[null, 13.03], [null, 4.56], [11.36, 4.57], [8.06, 7.13], [6.18, 5.65]]
    loudspeaker: [[null, 6.69], [null, 6.00], [7.95, 5.46], [9.53, 8.28], [6.39, 5.74]]
    rifle: [[null, 6.64], [null, 2.67], [4.46, 2.55], [5.31, 4.28], [5.44, 4.30]]
    sofa: [[null, 5.50], [null, 5.38], [6.06, 4.44], [4.43, 3.93], [4.07, 3.57]]
    table: [[null, 5.26], [null, 4.10], [6.65, 3.84], [4.59, 4.26], [3.27, 3.14]]
    telephone: [[null, 4.61], [null, 3.50], [3.91, 3.10], [4.98, 4.72], [3.16, 2.90]]
    vessel: [[null, 6.82], [null, 3.59], [6.30, 3.81], [4.13, 3.85], [3.79, 3.52]]
    mean: [[null, 5.93], [null, 4.13], [6.14, 3.59], [4.68, 4.26], [3.91, 3.56]]

# "Average CD of multiple-unseen-category experiments on ShapeNet".
tab:shapenet-unseen:
  mean: categories
  methods: ["3D-LMNet", "Ours-S_dt", "Ours-S_d+t"]
  rows:
    bed: [[13.56, 7.13], [12.82, 8.43], [11.46, 6.51]]
    bookshelf: [[7.47, 4.68], [8.99, 7.96], [5.63, 4.89]]
    guitar: [[8.19, 6.40], [7.07, 7.29], [5.96, 6.33]]
    laptop: [[19.42, 5.21], [9.76, 7.58], [7.08, 5.67]]
    motorcycle: [[7.00, 5.91], [7.32, 6.75], [7.03, 5.79]]
    train: [[6.59, 4.07], [9.16, 4.38], [9.54, 3.93]]
    mean: [[10.37, 5.57], [9.19, 7.06], [7.79, 5.52]]

# "Average CD on both seen and unseen category on Pix3D dataset", 1,024 ground-truth points per
# model; the unseen categories are starred in the paper, the means are its mean-seen and mean-unseen,
# means over test images (4476 seen, 1048 unseen; the paper gives no count per category).
tab:pix3d-seen-unseen:
  mean: images
  methods: ["PSGN", "3D-LMNet", "OptMVS", "Ours-S_dt", "Ours-S_d+t"]
  seen:
    chair: [[null, 8.98], [9.50, 5.46], [8.86, 7.23], [8.35, 7.40], [7.28, 6.05]]
    sofa: [[null, 7.27], [7.82, 6.54], [8.25, 8.00], [8.54, 7.18], [8.41, 6.83]]
    table: [[null, 8.84], [13.57, 7.62], [9.09, 8.88], [9.52, 9.06], [8.53, 7.97]]
    mean: [[null, 8.55], [9.73, 6.04], [8.75, 7.67], [8.54, 7.55], [7.74, 6.53]]
  unseen:
    bed: [[null, 9.23], [13.11, 9.02], [12.69, 9.01], [10.91, 8.41], [11.04, 8.19]]
    bookcase: [[null, 8.24], [8.32, 6.64], [8.10, 8.35], [10.38, 9.72], [8.99, 8.44]]
    desk: [[null, 8.40], [11.75, 7.72], [9.01, 8.50], [8.64, 8.16], [7.64, 7.18]]
    misc: [[null, 9.84], [13.45, 11.34], [13.82, 12.36], [12.58, 11.03], [11.48, 9.30]]
    tool: [[null, 11.20], [13.64, 9.09], [14.98, 11.27], [13.27, 11.70], [12.18, 9.02]]
    wardrobe: [[null, 7.84], [9.46, 6.96], [6.96, 7.26], [9.15, 8.80], [8.33, 8.26]]
    mean: [[null, 8.81], [11.67, 8.22], [10.48, 8.83], [10.19, 8.86], [9.57, 8.07]]

# "Mean CD of partial shape P_d and completed shape S_d+t to ground truth": [P_d, Ours-S_d+t] per
# category of the multi-category task and its mean, then the single-category (chair) task, the
# last line of the paper's table.
tab:contribution:
  mean: models
  multi:
    airplane: [10.53, 4.19]
    bench: [7.85, 3.40]
    cabinet: [19.07, 4.88]
    car: [11.14, 2.90]
    chair: [8.69, 3.59]
    display: [12.43, 4.71]
    lamp: [11.95, 6.18]
    loudspeaker: [20.26, 6.39]
    rifle: [9.47, 5.44]
    sofa: [10.86, 4.07]
    table: [8.83, 3.27]
    telephone: [9.83, 3.16]
    vessel: [9.08, 3.79]
    mean: [10.58, 3.91]
  single:
    chair: [9.04, 3.04]

# "Relative CD improvements after ICP": [S-seen, S-unseen, P-seen, P-unseen] per method.
tab:icp_imp:
  "3D-LMNet": [0.42, 0.46, 0.38, 0.30]
  "Ours-S_d+t": [0.09, 0.29, 0.16, 0.16]

# The supplementary's "Average Chamfer Distance (CD) on both seen and unseen category on Pix3D
# dataset with 40K points as ground truth point cloud": the layout of tab:pix3d-seen-unseen.
tab:pix3d_dense:
  mean: images
  methods: ["PSGN", "3D-LMNet", "OptMVS", "Ours-S_dt", "Ours-S_d+t"]
  seen:
    chair: [[null, 8.36], [8.90, 4.72], [8.20, 6.54], [7.76, 6.78], [6.66, 5.37]]
    sofa: [[null, 6.33], [6.84, 5.53], [7.24, 7.05], [7.61, 6.19], [7.47, 5.84]]
    table: [[null, 8.07], [12.88, 6.79], [8.24, 8.06], [8.87, 8.37], [7.82, 7.20]]
    mean: [[null, 7.84], [9.02, 5.23], [7.98, 6.89], [7.86, 6.83], [7.03, 5.76]]
  unseen:
    bed: [[null, 8.47], [12.39, 8.24], [11.91, 8.19], [10.21, 7.67], [10.31, 7.41]]
    bookcase: [[null, 7.49], [7.49, 5.77], [7.17, 7.44], [9.54, 8.86], [8.18, 7.61]]
    desk: [[null, 7.70], [11.06, 6.98], [8.15, 7.73], [7.97, 7.45], [6.91, 6.42]]
    misc: [[null, 9.36], [12.98, 10.92], [13.28, 11.96], [12.10, 10.53], [10.97, 8.80]]
    tool: [[null, 10.92], [13.39, 8.80], [14.69, 10.98], [12.97, 11.39], [11.89, 8.71]]
    wardrobe: [[null, 6.96], [8.52, 5.95], [5.89, 6.27], [8.25, 7.89], [7.52, 7.43]]
    mean: [[null, 8.08], [10.95, 7.45], [9.65, 8.03], [9.48, 8.12], [8.85, 7.31]]
