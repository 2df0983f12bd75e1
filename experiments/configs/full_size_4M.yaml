description: Full suite — model size (Fig. 8), MIDAS w/ Pretrain at the 4M preset (prompt LM not counted), same data and steps
paper_row: null
scale: full
overrides: [policy=4M]
