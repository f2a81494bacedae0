# A hand-made file in the shape of NavGPT's nav_src/prompt/planner_prompt.py (our own words):
# the importer reads its module constants with ast.

PLANNER_PROMPT = """Split this route into steps: {instruction}

Steps:"""

ACTION_PROMPT = """Plan {action_plan}; past {history}; now {observation}; next {navigable_viewpoints}
Thought:"""

HISTORY_PROMPT = """Before: {history}
Last move: {previous_action}
Now: {observation}
New history:"""

MAKE_ACTION_TOOL_NAME = "step_tool"
MAKE_ACTION_TOOL_DESCRIPTION = (
    f'Moves one viewpoint on.\nAction: {MAKE_ACTION_TOOL_NAME}\nAction Input: "0123456789abcdef0123456789abcdef".'
)

BACK_TRACE_PROMPT = """Plan: {action_plan}
Past: {history}
Seen: {observation}
Thought:"""

BACK_TRACE_TOOL_NAME = "return_tool"
BACK_TRACE_TOOL_DESCRIPTION = f"Goes back to an earlier viewpoint, called as {BACK_TRACE_TOOL_NAME}('ID')."

VLN_ORCHESTRATOR_PROMPT = """Two tools: {tool_descriptions}
Pick from [{tool_names}].
Route: {action_plan}
Start: {init_observation}
Thought: off we go, {agent_scratchpad}"""

VLN_GPT4_PROMPT = """Tools:
{tool_descriptions}
Pick from [{tool_names}].
Route: {action_plan}
Start: {init_observation}
Thought: off we go, {agent_scratchpad}"""

VLN_GPT35_PROMPT = """Short form. {tool_descriptions} [{tool_names}]
Route: {action_plan}
Start: {init_observation}
Thought: go, {agent_scratchpad}"""
