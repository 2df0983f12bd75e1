description: Model-size sweep — MIDAS w/ Pretrain at the 4M preset (prompt LM not counted)
paper_row: null
overrides: [policy=4M]
