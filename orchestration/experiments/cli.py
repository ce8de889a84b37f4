def add_subparser(sub):
    pass
