"""`--llm heuristic`: a deterministic agent that answers MapGPT's prompts without a model.

It is a chat backend: it reads only the request's messages (so it proves the prompt carries
enough to navigate), and replies in the format an LLM would ("Thought: ...\nNew Planning:
...\nAction: B", or a JSON object when the request asks for one). Per step it
1. reads what the prompt shows: instruction, history, trajectory, map, supplementary places,
   surroundings, previous planning and the lettered options, from the parts the prompt builder
   keeps (`view_of`: any template's wording), or parsed back from the built-in wording's text
   (`read_prompt`: a prompt that arrives as messages only);
2. reads the instruction: clauses with their direction cues and landmarks (R2R), or the
   target object and where it is (REVERIE), matched against the object names the prompt shows;
3. stops when the target is in view (REVERIE) or the route looks done (R2R), else scores each
   option (landmarks, direction, unexplored places first, going back penalised) and, when no
   unexplored option remains, walks the map back towards the most promising supplementary place.
Its progress (clause, backtracking goal, where the target was seen) is written into New
Planning as a `[state: ...]` tag and read back at the next step.

Modules: tuning (weights), lexicon (stems, object names), prompt_reader, instructions, heuristic_policy,
reply (the reply text, the chat backend and the agent).
"""

from mapgpt_cli.agent.heuristic.heuristic_policy import HeuristicPolicy, HeuristicState, PickedOption
from mapgpt_cli.agent.heuristic.instructions import (
    Clause,
    InstructionPlan,
    analyse_instruction,
    direction_cue,
    split_clauses,
    target_stems,
)
from mapgpt_cli.agent.heuristic.lexicon import ObjectName, content_stems, object_names, scene_stems, stem
from mapgpt_cli.agent.heuristic.prompt_reader import PastStep, PromptOption, PromptView, read_prompt, view_of
from mapgpt_cli.agent.heuristic.reply import HeuristicAgent, HeuristicBackend, heuristic_agent, reply_for, reply_to
from mapgpt_cli.agent.heuristic.tuning import MODEL_NAME

__all__ = [
    "MODEL_NAME",
    "Clause",
    "HeuristicAgent",
    "HeuristicBackend",
    "HeuristicPolicy",
    "HeuristicState",
    "InstructionPlan",
    "ObjectName",
    "PastStep",
    "PickedOption",
    "PromptOption",
    "PromptView",
    "analyse_instruction",
    "content_stems",
    "direction_cue",
    "heuristic_agent",
    "object_names",
    "read_prompt",
    "reply_for",
    "reply_to",
    "scene_stems",
    "split_clauses",
    "stem",
    "target_stems",
    "view_of",
]
