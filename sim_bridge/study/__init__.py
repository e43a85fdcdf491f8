"""The fast-time study: the robots' search brains stepped in-process over kinematic robots."""
