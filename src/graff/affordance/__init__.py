"""Stage I of GRAFF: anticipate an object's affordance region from an image.

* :mod:`~graff.affordance.dataset`: render (image, visible-affordance mask) pairs;
* :mod:`~graff.affordance.model` and :mod:`~graff.affordance.train`: the FPN and its training;
* :mod:`~graff.affordance.evaluate`: IoU per object and prediction figures;
* :mod:`~graff.affordance.source`: predicted masks to the policy's affordance points;
* :mod:`~graff.affordance.experiment`: the whole experiment (``graff affordance reproduce``).

The command line is ``graff affordance render|train|eval|predict|reproduce``.
"""
