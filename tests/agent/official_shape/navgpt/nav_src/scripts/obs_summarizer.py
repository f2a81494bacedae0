"""A hand-made file of the official obs_summarizer.py's shape (not its text): two sum_type branches."""

sum_type = "list"

if sum_type == "single":
    summarize_prompt = PromptTemplate(  # noqa: F821 - never run, only read with ast
        template="Sum this place up.\n\n{description}\n\nIt is a",
        input_variables=["description"],
    )
elif sum_type == "list":
    summarize_prompt = PromptTemplate(  # noqa: F821
        template="Three views of one side:\n{description}\nOne sentence:",
        input_variables=["description"],
    )
