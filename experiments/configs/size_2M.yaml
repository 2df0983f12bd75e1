description: Model-size sweep — MIDAS w/ Pretrain at the 2M preset (prompt LM not counted)
paper_row: null
overrides: [policy=2M]
