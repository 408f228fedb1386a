# RESCO cologne1: a custom network (atsc_custom) with the settings of every other network.
base: atsc_custom
