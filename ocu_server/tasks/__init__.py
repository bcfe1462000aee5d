"""ocu_server.tasks: secondary tasks and questionnaires.

``prompts`` (TaskManager used by the Trial; task content and answers), ``mental_rotation``
(Shepard-Metzler cards), ``floor_plan`` (annotation scoring, random placements), ``tlx``
(NASA-TLX).
"""
