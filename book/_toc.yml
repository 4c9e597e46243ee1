# Table of contents (Jupyter Book 1.x, sphinx-external-toc). Paths are relative to the
# repository root, which is the book's source folder (see book/_config.yml).
format: jb-book
root: book/intro
parts:
  - caption: Chapters
    chapters:
      - file: notebooks/01_value_iteration
      - file: notebooks/02_gnn_executor
      - file: notebooks/03_xlvin
      - file: notebooks/04_maze
      - file: notebooks/05_cnap_continuous
      - file: notebooks/06_cnap_mujoco
      - file: notebooks/07_interpretation
      - file: notebooks/08_what_reproduces
  - caption: Back matter
    chapters:
      - file: book/references
  - caption: Appendix
    chapters:
      - file: book/appendix_graph_families
      - file: book/appendix_hyperparameters
      - file: book/appendix_provenance
      - file: book/running_on_a_cluster
      - file: book/appendix_developer
