# No approximator and no robust term in any step: the nominal dynamic surface controller (the baseline).
name: none
loop1: {kind: none}
loop2: {kind: none}
loop3: {kind: none}
