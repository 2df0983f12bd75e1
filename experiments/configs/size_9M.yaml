description: Model-size sweep — MIDAS w/ Pretrain at the 9M preset (prompt LM not counted)
paper_row: null
overrides: [policy=9M]
