description: Full suite — MIDAS w/ Encoder-Decoder, the prompt through cross-attention, AR action tokens kept
paper_row: MIDAS w/ Encoder-Decoder
scale: full
overrides: [policy.variant=midas_encdec]
