# Any SUMO network: the paper has no numbers for one, so its runs start from the ATSC Grid's
# reference settings (1M control steps, B = 1, T_B = 120, the Grid's reward settings).
base: atsc_grid
