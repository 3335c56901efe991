"""``atloc demo``: the embedded scenes, AtLoc and its no-attention ablation trained and compared.

1. generate the embedded street (RobotCar format) and indoor (7-Scenes
   format) scenes, unless they are already there;
2. measure this machine's training throughput with a few timed steps and
   plan the epochs of both models from it (``atloc.demo.plan``: the
   schedule is fitted in advance and never cut part-way; a machine too slow
   for ten minutes is told so before training starts);
3. train ``atloc`` and ``atloc-basic`` on the street's training traversals
   with the demo's recipe (``atloc.demo.recipe``), each into ``<out>/<model>``;
4. evaluate both on the test traversals LOOP1 and LOOP2;
5. build the explain layer's cheap outputs for both runs (``explain.demo``:
   gradient x input on the test sequences, attention summaries, feature
   distance on LOOP1 and PROBE_STATIC, t-SNE embeddings), planned inside the
   budget; on a machine too slow for both, training comes first and the
   plan says how to build them afterwards;
6. print the comparison with the mean-position baseline and write it, with
   the plan, the CPU and what was trained, to ``<out>/comparison.json``.

Modules: ``atloc.demo.defaults`` (what the demo trains and where it leaves it:
the one list of its models and sequences), ``atloc.demo.recipe`` (the training
values), ``atloc.demo.plan`` (epochs from measured throughput) and
``atloc.demo.run`` (the steps above; the explain step is passed in by the
caller, so nothing under ``atloc`` but the command's dispatcher imports ``explain``).

Runs already trained are reused, so a second ``atloc demo`` only re-evaluates.
"""
