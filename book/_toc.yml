# Table of contents. The chapters live in the top-level notebooks/ folder (no copies).
format: jb-book
root: book/intro
parts:
  - caption: Chapters
    chapters:
      - file: notebooks/01_rigid_body_dynamics
  - caption: Reference
    chapters:
      - file: book/api
      - file: book/references
