"""A TEXPLORE forest model as flat numpy arrays: the format the learner publishes and checks
(:mod:`shared.forest.format`) and the one jitted inference the learner and the planners
share (:mod:`shared.forest.inference`)."""
