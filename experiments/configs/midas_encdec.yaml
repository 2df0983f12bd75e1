description: MIDAS w/ Encoder-Decoder — the prompt enters through cross-attention; AR action tokens kept
paper_row: MIDAS w/ Encoder-Decoder
overrides: [policy.variant=midas_encdec]
